"""Wei et al., optimized-visibility tracking: a unicycle with a sector FoV
range-bearing sensor and an odometer tracks a moving target while it
localizes itself from known landmarks (EKF), steering to maximize the
probability of detecting the target at the next step."""
