# The paper's full agent: Double DQN + dueling head (use with replay=prioritized).
defaults:
  - dqn
  - _self_
name: double_dueling
double: true
dueling: true
