# A second, smaller layout: galley kitchen 4 m x 3.5 m with the door in the west wall.
world:
  name: kitchen-small
  doc: Galley kitchen, a different layout following the same schema.
  room:
    size: [4.0, 3.5]
    door: {wall: west, center: 1.0, width: 0.9}
  robot:
    urdf: ../robots/b21.urdf
    start: {x: 3.0, y: 0.6, yaw: 3.14159265}
  furniture:
    - {name: table, kind: table, shape: cylinder, size: [0.9, 0.9, 0.75], pose: {x: 2.0, y: 1.2}}
    - {name: chair-1, kind: chair, shape: box, size: [0.45, 0.45, 0.9], pose: {x: 2.0, y: 0.45}}
    - {name: counter, kind: counter, shape: box, size: [1.6, 0.6, 0.9], pose: {x: 2.2, y: 3.2}}
    - {name: stove, kind: stove, shape: box, size: [0.6, 0.6, 0.9], pose: {x: 3.3, y: 3.2}}
    - {name: sink, kind: sink, shape: box, size: [0.6, 0.6, 0.9], pose: {x: 1.1, y: 3.2}}
    - {name: cupboard, kind: cupboard, shape: box, size: [0.6, 1.0, 1.0], pose: {x: 3.7, y: 1.4}}
  places:
    table: {x: 1.18, y: 1.2, yaw: 0.0}
    table-east: {x: 2.82, y: 1.2, yaw: 3.14159265}
    cupboard: {x: 2.98, y: 1.4, yaw: 0.0}
    counter: {x: 2.2, y: 2.48, yaw: 1.5707963}
    stove: {x: 3.3, y: 2.48, yaw: 1.5707963}
    sink: {x: 1.1, y: 2.48, yaw: 1.5707963}
    door: {x: 1.2, y: 0.45, yaw: 3.14159265}
  objects:
    - {name: plate-1, type: plate, shape: cylinder, mass: 0.4, size: [0.22, 0.22, 0.02], at: cupboard, offset: [-0.12, -0.25]}
    - {name: plate-2, type: plate, shape: cylinder, mass: 0.4, size: [0.22, 0.22, 0.02], at: cupboard, offset: [-0.12, 0.25]}
    - {name: pasta, type: pasta, shape: box, mass: 0.5, size: [0.08, 0.18, 0.25], at: cupboard, offset: [-0.15, 0.0]}
    - {name: cup-1, type: cup, shape: cylinder, mass: 0.25, size: [0.08, 0.08, 0.1], at: counter, offset: [-0.2, -0.15]}
    - {name: cup-2, type: cup, shape: cylinder, mass: 0.25, size: [0.08, 0.08, 0.1], at: counter, offset: [0.2, -0.15]}
    - {name: fork-1, type: cutlery, shape: box, mass: 0.05, size: [0.02, 0.18, 0.015], at: counter, offset: [-0.05, -0.15]}
    - {name: knife-1, type: cutlery, shape: box, mass: 0.06, size: [0.02, 0.2, 0.015], at: counter, offset: [0.05, -0.15]}
    - {name: pot, type: pot, shape: cylinder, mass: 2.8, size: [0.28, 0.28, 0.18], at: stove, offset: [0.0, -0.12]}
    - {name: colander, type: colander, shape: cylinder, mass: 0.6, size: [0.22, 0.22, 0.1], at: sink, offset: [0.0, -0.12]}
  zones:
    - {name: floor-a, rect: [0.2, 1.9, 1.6, 2.7]}
    - {name: floor-b, rect: [2.6, 1.9, 3.4, 2.7]}
    - {name: floor-c, rect: [0.2, 0.2, 1.2, 0.9]}
  person:
    outside: {x: -1.0, y: 1.0}
    door: {x: 0.4, y: 1.0}
    spots:
      - {x: 0.6, y: 2.2}
  noise: {}
