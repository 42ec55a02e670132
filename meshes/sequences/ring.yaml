# The ring: push its top down 2 cm (an oval), then its bottom up 1 cm as well.
name: ring
scene: ../objects/ring.yaml
duration: 8.0
steps:
  - at: 0.0
    targets:
      - {near: [0.45, 0.0, 0.5], offset: [0.0, 0.0, -0.02]}
    ramp: 1.0
  - at: 4.0
    targets:
      - {near: [0.45, 0.0, 0.5], offset: [0.0, 0.0, 0.0]}
      - {near: [0.45, 0.0, 0.2], offset: [0.0, 0.0, 0.01]}
    ramp: 1.0
