# Prioritized experience replay (Eq. 16-17) on TorchRL's C++ sum tree. Priority = |TD error|^alpha.
kind: prioritized
size: 20000
alpha: 0.6
beta: 0.4                 # importance-sampling exponent at the start ...
beta_end: 1.0             # ... annealed linearly to this ...
beta_anneal_frames: null  # ... over this many frames (null: the whole run)
eps: 1.0e-6               # added to |TD error| so no transition has zero priority
sampling: independent     # independent: TorchRL's B draws on [0, total) | segments: Eq. 17, one draw per equal priority segment
