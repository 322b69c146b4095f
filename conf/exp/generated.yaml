# @package _global_
# The paper's agent and budget on a generated map (conf/terrain/generated.yaml): maps none of the
# paper's experiments or the search tuned on. terrain.index picks the map:
#   python -m hopper_rl.run +exp=generated terrain.index=3 +preset=repaired
defaults:
  - /budget: paper
  - override /terrain: generated
  - override /agent: double_dueling
