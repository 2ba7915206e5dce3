doc: >
  Uses a learned function from the plan: before each drive the robot asks the learned
  navigation-time model how long it will take (input conversion turns the raw poses and
  the carrying flag into the model's features; before any model exists the programmed
  function answers). The plan declares the learning spec of the function it calls
  (`learned:`), so `roll run plans/timed_tour.yaml` serves it; `--learned FILE` with
  another spec of `navigation_time` overrides it.
imports: [library.yaml]
learned: [../specs/learn/navigation_time.yaml]
plans:
  timed-tour:
    params: {places: "['counter', 'stove', 'sink', 'table', 'cupboard', 'door']"}
    body:
      - let: {total: 0.0}
      - for-each:
          var: p
          in: places
          body:
            - let: {eta: "navigation_time(fluent('robot'), place_pose(p), fluent('carrying'))"}
            - set: {total: "total + eta"}
            - go-to: {target: p}
      - return: total
