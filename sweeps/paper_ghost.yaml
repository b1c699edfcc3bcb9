# The paper's two ghost-factor tables (Mendez et al., ICRA 2018): ATE for
# eps_g in {0, 3, 5, 7} x {range-label, range-combined, rays} x {room, global}
# on the built-in office (the demo's simulated run), 10 seeds each.
#
#   sedar sweep sweeps/paper_ghost.yaml --out sweeps_out/paper_ghost
#   sedar sweep report sweeps_out/paper_ghost
#
# Protocol as `sedar demo` (configs/demo.yaml settings, every run starts at its
# maximum particle count and KLD adapts it): room level = Gaussian 2 m / 2 rad around
# the first true pose with 250..1000 particles; global = uniform over the building
# with 15000..50000. 3 modes x 4 ghost factors x 2 inits x 10 seeds = 240 cells in
# 6 programs (one per mode and init). See docs/SWEEPS.md for what was run here.
name: paper_ghost
sequences:
  - builtin: office
    frames: 600
modes: [range-label, range-combined, rays]
inits: [room, global]
particles:
  room: "250:1000"
  global: "15000:50000"
grid:
  ghost_factor: [0, 3, 5, 7]
seeds: 10
save_estimates: true
