# A Fig. 7-like 20-second session on the bar: drags of single nodes, a sketched arch, clears.
name: fig7_session
scene: yumi_bar
optimizer: {method: gauss_newton}
duration: 20.0
steps:
  - at: 1.0                      # drag the node nearest the bar's middle up by 5 cm over 1 s
    targets:
      - {near: [0.45, 0.0, 0.35], offset: [0.0, 0.0, 0.05]}
    ramp: 1.0
  - at: 4.0                      # and a point 8 cm to the left toward the robot by 3 cm
    targets:
      - {near: [0.45, 0.08, 0.35], offset: [-0.03, 0.0, 0.0]}
    ramp: 1.0
  - at: 7.0
    clear: true
  - at: 8.0                      # sketch an arch
    centerline: [[0.45, 0.16, 0.35], [0.45, 0.08, 0.37], [0.45, 0.0, 0.38], [0.45, -0.08, 0.37], [0.45, -0.16, 0.35]]
  - at: 12.0
    clear: true
  - at: 13.0                     # drag the middle down by 4 cm
    targets:
      - {near: [0.45, 0.0, 0.35], offset: [0.0, 0.0, -0.04]}
    ramp: 1.5
  - at: 17.0
    note: hold
