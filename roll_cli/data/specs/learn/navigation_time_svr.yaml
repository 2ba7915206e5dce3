# The navigation time model of navigation_time.yaml learned by a support vector machine
# (the paper's other learners: issue 17), on the same abstraction and features,
# standardized first (an RBF kernel measures distances between feature vectors). C is of
# the order of the target's spread (seconds); epsilon ignores errors below half a second.
learning-problem:
  name: navigation_time_svr
  doc: Predicted seconds for a navigate task, from where it starts and where it goes (a support vector machine).
  function: navigation_time(start, goal, carrying)
  experience: navigation
  features: [distance, turn, heading_change, carrying, start_x, start_y, goal_x, goal_y]
  target: duration
  learner:
    class: sklearn.pipeline.Pipeline
    params:
      steps:
        - [scale, {class: sklearn.preprocessing.StandardScaler}]
        - [svr, {class: sklearn.svm.SVR, params: {C: 100.0, epsilon: 0.5}}]
  fallback: programmed_navigation_time(start, goal)
  min-rows: 10
