# Place-object episodes seen as one manipulation mode: grip and release combined,
# and the grips split by outcome (the paper's automaton transformation, figure 2).
abstraction:
  name: place_episode
  source:
    experience: place
    collect: ../place.yaml
  steps:
    - combine: {modes: [grip, release], into: manipulation}
    - features:
        episode_time: "t_end - t_begin"
        manipulation_time: "sum(each('manipulation', 'duration'))"
        manipulation_steps: "len(each('manipulation', 'id'))"
        failures: "count(each('manipulation', 'outcome'), 'failed')"
        succeeded: "outcome == 'succeeded'"
