# set-table after plan transformation: the two independent place-object calls are
# reordered, steps are wrapped in with-retry, and extra steps are inserted. The
# experience specs are unchanged and must still record every matching task.
plans:
  set-table:
    body:
      - navigate: {goal: "place_pose('sink')"}
      - beep: {}
      - with-retry:
          times: 2
          body:
            - place-object: {object: "'plate'", goal: "'table'"}
      - place-object: {object: "'cup'", goal: "'table'"}
      - navigate: {goal: "place_pose('start')"}
  place-object:
    params: [object, goal]
    body:
      - let: {hand: "'left'", spot: "place_pose(goal)"}
      - count: {n: 2}
      - par:
          - navigate: {goal: "object_pose(object)"}
          - beep: {}
      - with-retry:
          times: 1
          body:
            - grip: {object: object, hand: hand}
      - seq:
          - navigate: {goal: spot}
          - beep: {}
      - release: {object: object, goal: spot}
