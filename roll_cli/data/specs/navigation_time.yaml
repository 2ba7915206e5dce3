# Experience for learning the navigation time model (Figure 7): every execution of the
# navigate primitive, in any plan.
name: navigation-time
automata:
  - automaton: navigation
    invariant: {plan-execution: navigate}
    begin:
      start: pose(fluent("robot"))
      goal: place_pose(local("goal")) if is_place(local("goal")) else pose(local("goal"))
      carrying: fluent("carrying")
      time: fluent("timestep")
    end:
      time: fluent("timestep")
      reached: pose(fluent("robot"))
      outcome: status()
      failure: failure()
