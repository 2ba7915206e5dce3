# Figure 7: the regression tree trained on artificial experience only.
learning-problem:
  name: navigation_time_artificial
  function: navigation_time(start, goal, carrying)
  experience: navigation_artificial
  features: [distance, turn, heading_change, carrying, start_x, start_y, goal_x, goal_y]
  target: duration
  learner:
    class: sklearn.tree.DecisionTreeRegressor
    params: {min_samples_leaf: 2, random_state: 0}
  fallback: programmed_navigation_time(start, goal)
  min-rows: 5
