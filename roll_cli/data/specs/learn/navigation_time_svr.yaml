# The navigation time model of navigation_time.yaml learned by a support vector machine
# (the paper's other learners: issue 17), on the same abstraction and features. The
# features are standardized first (an RBF kernel measures distances between feature
# vectors); the SVR itself keeps scikit-learn's defaults (C 1, epsilon 0.1, gamma
# 'scale'): docs/learning.md compares it with C 100, epsilon 0.5.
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
        - [svr, {class: sklearn.svm.SVR}]
  fallback: programmed_navigation_time(start, goal)
  min-rows: 10
