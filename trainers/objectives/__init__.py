"""Training objectives: behaviour cloning (bc.py) and PPO with the MoE terms (ppo.py)."""
