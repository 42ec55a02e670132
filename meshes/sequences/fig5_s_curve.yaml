# The paper's Fig. 5: the straight bar bent toward an S-shaped centre-line, then held.
name: fig5_s_curve
scene: yumi_bar
optimizer: {method: gauss_newton}
duration: 5.0   # the robot reaches the S in about 3.5 s at the default 30 % speed
steps:
  - at: 0.0
    centerline: {s_curve: 0.025}   # a vertical S of 25 mm amplitude
  - at: 1.5
    note: hold
