# A second layout for the robustness check of Figure 7 (docs/figure7.md): an L-shaped
# kitchen, 7 m x 6 m with its north-east corner (2 m x 2 m) walled off as a pantry block,
# the door in the east wall, the cooking line along the north wall of the long arm, the
# table in the south-west and the cupboard by the door.
# Only the geometry differs from the default kitchen (data/worlds/kitchen.yaml): physics,
# robot, person timing and noise are the same values, so that a claim that changes
# between the two layouts changes because of the room, not because of a parameter.
# Coordinates: metres, x east, y north, origin at the south-west inner corner; yaw radians.
world:
  name: kitchen-l
  doc: L-shaped kitchen (7 x 6 m, north-east corner walled off), door in the east wall.
  room:
    size: [7.0, 6.0]
    wall_thickness: 0.1
    wall_height: 1.2
    floor_friction: 0.6
    door: {wall: east, center: 2.8, width: 1.0}
  physics:
    time_step: 0.016666666666666666   # 1/60 s
    control_dt: 0.1
    solver_iterations: 10
    grid_resolution: 0.05
  robot:
    urdf: ../robots/b21.urdf
    start: {x: 4.5, y: 2.6, yaw: 3.14159265}
    max_speed: 0.6
    max_accel: 0.5
    max_turn_rate: 1.2
    turn_accel: 2.0
    drive_force: 50.0
    traction: 0.12
    carry_speed_factor: 0.25
    clearance: 0.04
    slow_distance: 0.5
    goal_tolerance: 0.04
    yaw_tolerance: 0.04
    reach: 0.75
    approach_tolerance: 0.7
    arm_speed: 0.4
    arm_base_time: 1.0
    max_single_hand_mass: 2.0
    camera_fov: 1.6
    camera_range: 4.0
    laser_rays: 9
    laser_range: 4.0
  furniture:
    # the walled-off corner that makes the room an L (x 5..7, y 4..6)
    - {name: pantry-wall, kind: wall, shape: box, size: [2.0, 2.0, 1.2], pose: {x: 6.0, y: 5.0}, color: [0.85, 0.85, 0.8, 1]}
    - {name: table, kind: table, shape: box, size: [1.4, 0.8, 0.75], pose: {x: 2.2, y: 2.0}, color: [0.6, 0.4, 0.2, 1]}
    - {name: chair-1, kind: chair, shape: box, size: [0.45, 0.45, 0.9], pose: {x: 1.75, y: 1.28}, color: [0.5, 0.3, 0.1, 1]}
    - {name: chair-2, kind: chair, shape: box, size: [0.45, 0.45, 0.9], pose: {x: 2.65, y: 1.28}, color: [0.5, 0.3, 0.1, 1]}
    - {name: chair-3, kind: chair, shape: box, size: [0.45, 0.45, 0.9], pose: {x: 2.2, y: 2.72}, color: [0.5, 0.3, 0.1, 1]}
    - {name: sink, kind: sink, shape: box, size: [0.6, 0.6, 0.9], pose: {x: 0.9, y: 5.7}, color: [0.7, 0.7, 0.8, 1]}
    - {name: counter, kind: counter, shape: box, size: [1.6, 0.6, 0.9], pose: {x: 2.3, y: 5.7}, color: [0.8, 0.8, 0.7, 1]}
    - {name: stove, kind: stove, shape: box, size: [0.6, 0.6, 0.9], pose: {x: 3.9, y: 5.7}, color: [0.2, 0.2, 0.2, 1]}
    - {name: cupboard, kind: cupboard, shape: box, size: [0.6, 1.2, 1.0], pose: {x: 6.7, y: 1.0}, color: [0.9, 0.9, 0.9, 1]}
    - {name: bin, kind: bin, shape: cylinder, size: [0.35, 0.35, 0.6], pose: {x: 4.7, y: 5.6}, color: [0.3, 0.5, 0.3, 1]}
  places:
    # where the robot stands to work at a piece of furniture, facing it
    table: {x: 1.08, y: 2.0, yaw: 0.0}
    table-east: {x: 3.32, y: 2.0, yaw: 3.14159265}
    cupboard: {x: 5.98, y: 1.0, yaw: 0.0}
    counter: {x: 2.3, y: 4.98, yaw: 1.5707963}
    stove: {x: 3.9, y: 4.98, yaw: 1.5707963}
    sink: {x: 0.9, y: 4.98, yaw: 1.5707963}
    door: {x: 6.5, y: 3.55, yaw: 0.0}
  objects:
    - {name: plate-1, type: plate, shape: cylinder, mass: 0.4, size: [0.22, 0.22, 0.02], at: cupboard, offset: [-0.12, -0.3]}
    - {name: plate-2, type: plate, shape: cylinder, mass: 0.4, size: [0.22, 0.22, 0.02], at: cupboard, offset: [-0.12, 0.3]}
    - {name: pasta, type: pasta, shape: box, mass: 0.5, size: [0.08, 0.18, 0.25], at: cupboard, offset: [-0.15, 0.0]}
    - {name: cup-1, type: cup, shape: cylinder, mass: 0.25, size: [0.08, 0.08, 0.1], at: counter, offset: [-0.25, -0.15]}
    - {name: cup-2, type: cup, shape: cylinder, mass: 0.25, size: [0.08, 0.08, 0.1], at: counter, offset: [0.25, -0.15]}
    - {name: fork-1, type: cutlery, shape: box, mass: 0.05, size: [0.02, 0.18, 0.015], at: counter, offset: [-0.05, -0.15]}
    - {name: knife-1, type: cutlery, shape: box, mass: 0.06, size: [0.02, 0.2, 0.015], at: counter, offset: [0.05, -0.15]}
    - {name: pot, type: pot, shape: cylinder, mass: 2.8, size: [0.28, 0.28, 0.18], at: stove, offset: [0.0, -0.12]}
    - {name: colander, type: colander, shape: cylinder, mass: 0.6, size: [0.22, 0.22, 0.1], at: sink, offset: [0.0, -0.12]}
  zones:
    - {name: sink-tiles, rect: [0.2, 4.3, 1.6, 5.3], friction: 0.35, drying_time: 90}
    - {name: floor-a, rect: [0.2, 3.2, 1.6, 4.2], friction: 0.6, drying_time: 60}
    - {name: floor-b, rect: [3.2, 3.2, 4.6, 4.4], friction: 0.6, drying_time: 60}
    - {name: floor-c, rect: [3.8, 0.2, 5.4, 1.4], friction: 0.6, drying_time: 60}
  person:
    radius: 0.25
    speed: 1.1
    outside: {x: 8.2, y: 2.8}
    door: {x: 6.55, y: 2.8}
    spots:
      - {x: 0.7, y: 3.6}
      - {x: 4.4, y: 1.0}
      - {x: 4.0, y: 3.4}
    absent: [25.0, 70.0]
    present: [6.0, 18.0]
  noise:
    placement: 0.015        # m, std of object placement jitter
    actuation: 0.03         # relative std of executed vs commanded velocity
    perception_miss: 0.05   # probability a visible object is missed
    wet_slip: 0.15          # extra relative velocity noise on a fully wet floor
