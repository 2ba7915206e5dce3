doc: >
  Cook pasta: many short navigation tasks between stove, sink, counter and cupboard
  (uncommon when setting the table), with the heavy pot (2.8 kg) gripped with both hands.
imports: [library.yaml]
plans:
  cook-pasta:
    params: {boil: 8.0}
    body:
      - place-object: {object: "'colander'", place: "'counter'", goal: "surface_pose('counter', 0.0, 0.1)"}
      - place-object: {object: "'pot'", place: "'sink'", goal: "surface_pose('sink', 0.0, -0.12)"}
        label: pot-to-sink
      - wait: 5.0
        label: fill-water
      - pick-up: {object: "'pot'", hand: "'both'"}
      - carry: {object: "'pot'", place: "'stove'", goal: "surface_pose('stove', 0.0, -0.12)"}
      - place-object: {object: "'pasta'", place: "'stove'", goal: "surface_pose('stove', 0.2, 0.08)"}
      - wait: boil
        label: boil
      - go-to: {target: "'counter'"}
      - pick-up: {object: "'colander'", hand: "'right'"}
      - carry: {object: "'colander'", place: "'sink'", goal: "surface_pose('sink', 0.0, -0.1)"}
      - go-to: {target: "'stove'"}
