# A foam ring (make_ring: 150 mm mean radius, 20 x 20 mm section) standing in the y-z plane,
# held at the two ends of its horizontal diameter, 1 cm of the ring on either side of each.
name: ring
robot: yumi
theta0: reference
object:
  mesh: ring.msh
  # the ring's axis (its z) along world x, its y along world y: it passes through both grasp points
  placement: {position: [0.45, 0.0, 0.35], rotation_deg: [0, 90, 0]}
  material: {youngs_modulus: 50e3, poisson_ratio: 0.3, density: 40}
grips:
  # in each grasp frame: x is up (along the ring there), y and z across its section
  left:
    link: gripper_l_grasp
    box: {center: [0, 0, 0], size: [0.02, 0.0201, 0.0201]}
  right:
    link: gripper_r_grasp
    box: {center: [0, 0, 0], size: [0.02, 0.0201, 0.0201]}
