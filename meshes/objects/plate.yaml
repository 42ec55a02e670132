# A thin foam plate (320 x 80 x 10 mm) held flat by its short ends, 2 cm of each in a gripper.
name: plate
robot: yumi
theta0: reference
object:
  mesh: plate.msh
  placement: between_grippers   # its length along the grasp line, 80 mm across, 10 mm thick
  material: {youngs_modulus: 50e3, poisson_ratio: 0.3, density: 40}
grips:
  # in each grasp frame: x is up (the plate's thickness), y across the plate, z along it
  left:
    link: gripper_l_grasp
    box: {center: [0, 0, 0], size: [0.0101, 0.0801, 0.0201]}
  right:
    link: gripper_r_grasp
    box: {center: [0, 0, 0], size: [0.0101, 0.0801, 0.0201]}
