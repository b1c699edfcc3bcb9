# Settings of `sedar demo` (the built-in office). Everything not named here keeps
# nav2 AMCL's default. Usable as `sedar localise SEQ --config` on your own runs.
#
# Odometry noise matched to the simulated TurtleBot's wheel odometry (a few percent
# per metre), as one tunes nav2's alphas to a robot; nav2's 0.2 is for a much worse one.
alpha1: 0.05
alpha2: 0.05
alpha3: 0.05
alpha4: 0.05
alpha5: 0.05
# 60 columns of one camera are strongly correlated; their plain product collapses the
# weights onto a few particles in the first update. Tempering the log likelihood
# (one value for every approach) keeps the comparison fair; 0.1 is what global
# localisation on the small test building needed (tests/test_global.py).
likelihood_exponent: 0.1
