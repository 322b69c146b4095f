defaults:
  - dqn
  - _self_
name: double
double: true
