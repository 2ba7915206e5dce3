# Small plans for the automata end-to-end tests (toy world).
plans:
  set-table:
    body:
      - navigate: {goal: "place_pose('sink')"}
      - place-object: {object: "'cup'", goal: "'table'"}
      - place-object: {object: "'plate'", goal: "'table'"}
      - navigate: {goal: "place_pose('start')"}
  place-object:
    params: [object, goal]
    body:
      - let: {hand: "'right'", spot: "place_pose(goal)"}
      - navigate: {goal: "object_pose(object)"}
      - grip: {object: object, hand: hand}
      - navigate: {goal: spot}
      - release: {object: object, goal: spot}
  cook:
    body:
      - place-object: {object: "'pot'", goal: "'counter'"}
      - place-object: {object: "'cup'", goal: "'table'"}
  household:
    body:
      - navigate: {goal: "place_pose('door')"}
      - clean-floor: {}
      - navigate: {goal: "place_pose('start')"}
  clean-floor:
    body:
      - for-each:
          var: zone
          in: "['sink', 'counter']"
          body:
            - go-to: {target: zone}
            - beep: {}
  go-to:
    params: [target]
    body:
      - navigate: {goal: "place_pose(target)"}
        label: drive
