# Settings of `python bench/floorplans.py --init global --config bench/floorplans_global.yaml`:
# the demo's (configs/demo.yaml: alphas 0.05, exponent 0.1) with the paper's global
# particle counts (15k-50k, KLD).
alpha1: 0.05
alpha2: 0.05
alpha3: 0.05
alpha4: 0.05
alpha5: 0.05
likelihood_exponent: 0.1
min_particles: 15000
max_particles: 50000
