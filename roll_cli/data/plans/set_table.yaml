doc: Set the table (the Figure 7 plan); about seven navigation tasks per run.
imports: [library.yaml]
plans:
  set-the-table:
    doc: >
      Bring two plates from the cupboard (both at once, one in each hand), a cup from the
      counter and the cutlery to the table, then park the robot by the door.
    params: {park: "'door'"}
    body:
      - fetch: {object: "'plate-1'", hand: "'right'"}
      - pick-up: {object: "'plate-2'", hand: "'left'"}
      - go-to: {target: "'table'"}
      - put-down: {object: "'plate-1'", goal: "place_offset('table', 0.67, -0.2)"}
      - put-down: {object: "'plate-2'", goal: "place_offset('table', 0.67, 0.2)"}
      - fetch: {object: "'cup-1'", hand: "'right'"}
      - pick-up: {object: "'cup-2'", hand: "'left'"}
      - carry: {object: "'cup-1'", place: "'table-east'", goal: "place_offset('table-east', 0.67, -0.2)"}
      - put-down: {object: "'cup-2'", goal: "place_offset('table-east', 0.67, 0.2)"}
      - fetch: {object: "'fork-1'", hand: "'right'"}
      - pick-up: {object: "'knife-1'", hand: "'left'"}
      - carry: {object: "'fork-1'", place: "'table'", goal: "place_offset('table', 0.52, -0.1)"}
      - put-down: {object: "'knife-1'", goal: "place_offset('table', 0.52, 0.12)"}
      - go-to: {target: park}
