"""What both trainers need around the training loop: CLI entry, logger, seeding, timing."""
