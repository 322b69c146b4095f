"""Figures and Table 3 from hopper_rl run and sweep directories: ``python -m analysis PATH``."""
