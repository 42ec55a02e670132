# The paper's foam bar with a stiffer insert in its middle 83 mm (bar_with_insert.msh: Gmsh
# physical volumes "foam" and "insert"), held like the default bar: 2 cm of each end in a gripper.
name: bar_with_insert
robot: yumi
theta0: reference
object:
  mesh: bar_with_insert.msh
  placement: between_grippers   # its length along the grasp line, centred between the grippers
  material: {youngs_modulus: 50e3, poisson_ratio: 0.3, density: 40}   # the foam
  regions:                      # a material per region; what is not given comes from material
    insert: {youngs_modulus: 150e3, density: 60}
grips:
  # in each grasp frame: x is up, y across the bar, z along it
  left:
    link: gripper_l_grasp
    box: {center: [0, 0, 0], size: [0.0301, 0.0301, 0.0201]}
  right:
    link: gripper_r_grasp
    box: {center: [0, 0, 0], size: [0.0301, 0.0301, 0.0201]}
