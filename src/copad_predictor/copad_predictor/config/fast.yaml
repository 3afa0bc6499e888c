# Latency preset for the live node on CPU (see MODEL.md "Speed"): narrower per-step encoder,
# one graph / PTA layer, 16 lane neighbours, one mixer block over 5 patches of 10 steps.
# Any field not named keeps the default (config/default.yaml).
step_dim: 64
num_graph_layers: 1
num_pta_layers: 1
max_lane_neighbors: 16
num_mixer_layers: 1
decoder_patch: 10
