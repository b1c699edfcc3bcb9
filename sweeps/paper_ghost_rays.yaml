# The rays third of sweeps/paper_ghost.yaml: eps_g in {0, 3, 5, 7} x {room, global},
# the demo's 600-frame office run, 10 seeds (80 cells in 2 programs). Rerun in session 4
# after rays lost their 10 m length cap (ray_max_range <= 0, the new default); the
# range modes cast no rays, so their rows of paper_ghost.yaml are unchanged.
# Results in docs/SWEEPS.md.
#
#   sedar sweep sweeps/paper_ghost_rays.yaml --out sweeps_out/paper_ghost_rays
#   sedar sweep report sweeps_out/paper_ghost_rays
name: paper_ghost_rays
sequences:
  - builtin: office
    frames: 600
modes: [rays]
inits: [room, global]
particles:
  room: "250:1000"
  global: "15000:50000"
grid:
  ghost_factor: [0, 3, 5, 7]
seeds: 10
save_estimates: true
