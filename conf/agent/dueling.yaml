defaults:
  - dqn
  - _self_
name: dueling
dueling: true
