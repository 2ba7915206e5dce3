# Anchored in the world: active while the fluent person-in-kitchen holds (edges are
# detected per tick), whatever the plan is doing.
name: person-in-kitchen
automata:
  - automaton: person-in-kitchen
    invariant: {fluent: person-in-kitchen}
    begin:
      time: fluent("timestep")
      robot: pose(fluent("robot"))
    interval:
      rate: 2
      data:
        person: fluent("person")
    end:
      time: fluent("timestep")
      stayed: duration()
