# The paper's example (Kirsch & Beetz, section 3.3): experience for learning which hand
# to grip with. One activation per execution of plan place-object; the grip and release
# inside it are its children (grips and releases elsewhere are not recorded here).
# The paper writes (pose (:local object place-automaton)); our plans name objects, so
# the world function object_pose gives the object's pose at that moment.
name: place
doc: Place-object episodes with their grip and release sub-episodes (paper, section 3.3).
automata:
  - automaton: place
    invariant: {plan-execution: place-object}
    begin:
      object-goal: place_pose(local("goal")) if is_place(local("goal")) else pose(local("goal"))
    end:
      # hand is bound by a let inside place-object, after the task began; at the end
      # it holds the hand that was used (the paper records it at begin).
      used-arm: local("hand")
      outcome: status()
    children:
      - automaton: grip
        invariant: {plan-execution: grip}
        begin:
          robot: pose(fluent("robot"))
          object: object_pose(local("object", "place"))
          time: fluent("timestep")
        end:
          time: fluent("timestep")
      - automaton: release
        invariant: {plan-execution: release}
        begin:
          time: fluent("timestep")
        end:
          reached: object_pose(local("object", "place"))   # where the object ended up
          time: fluent("timestep")
