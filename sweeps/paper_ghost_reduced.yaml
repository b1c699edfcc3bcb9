# The reduced run of paper_ghost.yaml that fits a 2-core CPU in minutes (docs/SWEEPS.md):
# room level only, 2 seeds, 150 frames of the built-in office (simulated with
# frames: 150, so a shorter drive than the 600-frame one), all else as paper_ghost.yaml.
#
#   sedar sweep sweeps/paper_ghost_reduced.yaml --out sweeps_out/paper_ghost_reduced
name: paper_ghost_reduced
sequences:
  - builtin: office
    frames: 150
modes: [range-label, range-combined, rays]
inits: [room]
particles:
  room: "250:1000"
grid:
  ghost_factor: [0, 3, 5, 7]
seeds: 2
save_estimates: true
