# Navigation only while cleaning the floor: the navigation automaton is a child of an
# automaton anchored on clean-floor, so navigate tasks of other plans in the same run are
# not recorded.
name: navigation-while-cleaning
automata:
  - automaton: cleaning
    invariant: {plan-execution: clean-floor}
    begin:
      time: fluent("timestep")
      wetness: fluent("floor-wetness")
    end:
      time: fluent("timestep")
      outcome: status()
    children:
      - automaton: navigation
        invariant: {plan-execution: navigate}
        begin:
          start: pose(fluent("robot"))
          goal: place_pose(local("goal")) if is_place(local("goal")) else pose(local("goal"))
          time: fluent("timestep")
        interval:
          rate: 10
          data:
            velocity: fluent("robot-velocity")
        end:
          time: fluent("timestep")
          outcome: status()
