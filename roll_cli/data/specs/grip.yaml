# The paper's plan-automaton: every execution of grip, wherever it occurs.
name: grip
automata:
  - automaton: grip
    invariant: {plan-execution: grip}
    begin:
      object: local("object")
      hand: local("hand")
      robot: pose(fluent("robot"))
      time: fluent("timestep")
    end:
      time: fluent("timestep")
      duration: duration()
      outcome: status()
      failure: failure()
