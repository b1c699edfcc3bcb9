# A 2-D grid (heatmaps in `sedar sweep report`): range-combined's mixture weight
# against the ghost factor, room level, on the built-in office.
name: example_2d
sequences:
  - builtin: office
    frames: 150
modes: [range-combined]
inits: [room]
grid:
  ghost_factor: [0, 3, 7]
  w_occ: [0.1, 0.25, 0.5]
seeds: 2
