# Figure 7: the artificial training set, a second link on the shared navigation features.
abstraction:
  name: navigation_artificial
  doc: "Artificial navigation experience: the randomly generated navigation tasks of plan random-navigation."
  source: {abstraction: navigation}
  steps:
    - filter: "plan == 'random-navigation'"
    - features:
        duration: duration
        distance: distance
        turn: turn
        heading_change: heading_change
        carrying: carrying
        start_x: start_x
        start_y: start_y
        goal_x: goal_x
        goal_y: goal_y
