# The room-level half of sweeps/paper_ghost.yaml: eps_g in {0, 3, 5, 7} x
# {range-label, range-combined, rays}, room-level start, the demo's 600-frame office
# run, 10 seeds (120 cells in 3 programs). Results in docs/SWEEPS.md.
#
#   sedar sweep sweeps/paper_ghost_room.yaml --out sweeps_out/paper_ghost_room
#   sedar sweep report sweeps_out/paper_ghost_room
name: paper_ghost_room
sequences:
  - builtin: office
    frames: 600
modes: [range-label, range-combined, rays]
inits: [room]
particles:
  room: "250:1000"
grid:
  ghost_factor: [0, 3, 5, 7]
seeds: 10
