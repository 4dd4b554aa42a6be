"""Behaviour cloning's data side: the training set (data.py) and DAgger's learner roll-outs (dagger.py)."""
