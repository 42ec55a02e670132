# A U-shaped foam part (make_u_part, 30 x 20 mm section) held by the tips of its arms, which
# point away from the robot; each gripper holds the last 2 cm of an arm.
name: u_part
robot: yumi
theta0: reference
object:
  mesh: u_part.msh
  # the arms' tips on the grasp points (0.45, +-0.15, 0.35), the arms along +x
  placement: {position: [0.45, 0.0, 0.35], rotation_deg: [0, 0, 0]}
  material: {youngs_modulus: 50e3, poisson_ratio: 0.3, density: 40}
grips:
  # in each grasp frame: x is up, y along the arm, z across it
  left:
    link: gripper_l_grasp
    box: {center: [0, 0, 0], size: [0.0201, 0.0201, 0.0301]}
  right:
    link: gripper_r_grasp
    box: {center: [0, 0, 0], size: [0.0201, 0.0201, 0.0301]}
