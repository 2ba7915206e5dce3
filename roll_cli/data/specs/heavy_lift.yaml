# The paper's section 2 example: lifting objects heavier than 2 kg. Active as soon as a
# grip starts whose object fulfils the guard; records the hand(s) used and the time needed.
name: heavy-lift
automata:
  - automaton: heavy-lift
    invariant: {plan-execution: grip}
    guard: object_mass(local("object")) > 2
    begin:
      object: local("object")
      mass: object_mass(local("object"))
      hand: local("hand")
      time: fluent("timestep")
    end:
      both-hands: bool(fluent("held-left")) and bool(fluent("held-right"))
      held-left: fluent("held-left")
      held-right: fluent("held-right")
      time-needed: duration()
      outcome: status()
      failure: failure()
