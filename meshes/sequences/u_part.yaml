# The U-shaped part: lift the middle of its base 3 cm, then bring it 2 cm toward the robot.
name: u_part
scene: ../objects/u_part.yaml
duration: 10.0
steps:
  - at: 0.0
    targets:
      - {near: [0.585, 0.0, 0.35], offset: [0.0, 0.0, 0.03]}
    ramp: 1.0
  - at: 4.0
    targets:
      - {near: [0.585, 0.0, 0.35], offset: [-0.02, 0.0, 0.0]}
    ramp: 1.0
