# @package collector
# The paper experiments' frame budget (+exp=discrete, terrainA, terrainB, perturbNpct): the paper's
# first successes came at 110k-180k frames (Table 3); 200k covers them (~17 min at the faithful
# agent's ~200 frames/s on 2 cores). Raise it with collector.total_frames=...
total_frames: 200000
