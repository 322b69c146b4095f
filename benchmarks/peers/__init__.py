"""Peer baselines: off-the-shelf RL libraries run on the same rover MDP as hopper_rl's agents.

Needs the ``peers`` extra (``pip install -e .[peers]``: stable-baselines3, gymnasium).
"""
