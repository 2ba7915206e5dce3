# The navigation time model of navigation_time.yaml learned by a neural network (the
# paper's other learners: issue 17), on the same abstraction and features. The features
# are metres and radians of different ranges, so they are standardized first. Adam stops
# when 10 % of the rows held out stop improving (early_stopping): without it 2000 epochs on
# 200 rows end in a ConvergenceWarning.
learning-problem:
  name: navigation_time_mlp
  doc: Predicted seconds for a navigate task, from where it starts and where it goes (a neural network).
  function: navigation_time(start, goal, carrying)
  experience: navigation
  features: [distance, turn, heading_change, carrying, start_x, start_y, goal_x, goal_y]
  target: duration
  learner:
    class: sklearn.pipeline.Pipeline
    params:
      steps:
        - [scale, {class: sklearn.preprocessing.StandardScaler}]
        - [mlp, {class: sklearn.neural_network.MLPRegressor,
                 params: {hidden_layer_sizes: [32, 32], alpha: 0.001, early_stopping: true, max_iter: 2000,
                         random_state: 0}}]
  fallback: programmed_navigation_time(start, goal)
  min-rows: 10
