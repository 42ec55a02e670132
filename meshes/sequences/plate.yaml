# The plate: lift its middle 2 cm, then bend it into a shallow S (one quarter up, the other down).
name: plate
scene: ../objects/plate.yaml
duration: 10.0
steps:
  - at: 0.0
    targets:
      - {near: [0.45, 0.0, 0.35], offset: [0.0, 0.0, 0.02]}
    ramp: 1.0
  - at: 4.0
    targets:
      - {near: [0.45, 0.08, 0.35], offset: [0.0, 0.0, 0.01]}
      - {near: [0.45, -0.08, 0.35], offset: [0.0, 0.0, -0.02]}
    ramp: 1.0
