# How much does the Fig. 5 S-curve depend on the foam's stiffness and Poisson ratio? Every
# combination below is one optimization of the default bar toward the S (`pliant sweep` this file).
name: fig5_stiffness
scene: bar
job: {s_curve: 0.025}          # the S of 25 mm amplitude
optimizer: {method: gauss_newton, max_iterations: 100}
grid:
  youngs_modulus: [25e3, 40e3, 60e3, 100e3]   # Pa: about the default 50 kPa, -50 % to +100 %
  poisson_ratio: [0.25, 0.45]
  density: 40
