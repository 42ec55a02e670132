# The paper's Fig. 4: the square frame with four node targets near its corners.
name: fig4_frame
scene: yumi_frame
optimizer: {method: gauss_newton}
duration: 4.0
steps:
  - at: 0.0
    targets:                     # the corners' rest positions: lift two, lower two
      - {near: [0.615, 0.165, 0.35], offset: [0.0, 0.0, 0.03]}
      - {near: [0.615, -0.165, 0.35], offset: [0.0, 0.0, 0.03]}
      - {near: [0.285, 0.165, 0.35], offset: [0.0, 0.0, -0.02]}
      - {near: [0.285, -0.165, 0.35], offset: [0.0, 0.0, -0.02]}
  - at: 2.0
    note: hold
