"""hopper_rl: deep-RL path planning for asteroid hopping rovers (Jiang et al. 2020), reproducible.

Layers, bottom to top: ``terrain`` -> ``env`` -> (``oracle``, ``agents``) -> ``train`` (uses
``record``) -> entry points ``run``, ``plan``, ``evaluate``. A lower layer never imports a higher one.
"""

__version__ = "0.1.0"
