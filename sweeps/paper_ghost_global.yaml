# The global half of sweeps/paper_ghost.yaml: eps_g in {0, 3, 5, 7} x
# {range-label, range-combined, rays}, uniform global start (15k-50k particles), the demo's 600-frame office
# run, 10 seeds (120 cells in 3 programs). Results in docs/SWEEPS.md.
#
#   sedar sweep sweeps/paper_ghost_global.yaml --out sweeps_out/paper_ghost_global
#   sedar sweep report sweeps_out/paper_ghost_global
name: paper_ghost_global
sequences:
  - builtin: office
    frames: 600
modes: [range-label, range-combined, rays]
inits: [global]
particles:
  global: "15000:50000"
grid:
  ghost_factor: [0, 3, 5, 7]
seeds: 10
