# The paper's navigation time model (Figure 7): a regression tree.
learning-problem:
  name: navigation_time
  doc: Predicted seconds for a navigate task, from where it starts and where it goes.
  function: navigation_time(start, goal, carrying)
  experience: navigation
  features: [distance, turn, heading_change, carrying, start_x, start_y, goal_x, goal_y]
  target: duration
  learner:
    class: sklearn.tree.DecisionTreeRegressor
    params: {min_samples_leaf: 2, random_state: 0}
  fallback: programmed_navigation_time(start, goal)
  min-rows: 10
