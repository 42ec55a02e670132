# How robust is the Fig. 4 frame sequence to material values nobody measured well? A random
# sample of E, nu and rho, each task running the sequence with every step settled in turn.
name: fig4_material_sample
job: {sequence: ../sequences/fig4_frame.yaml}   # the sequence names its scene (the frame)
optimizer: {method: gauss_newton, max_iterations: 100}
random:
  samples: 16
  seed: 1
  youngs_modulus: {log_uniform: [25e3, 100e3]}  # Pa
  poisson_ratio: {uniform: [0.25, 0.45]}
  density: {uniform: [30, 50]}                  # kg/m^3
