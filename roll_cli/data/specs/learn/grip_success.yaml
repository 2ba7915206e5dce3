# The same place experiences serve a second problem: how likely a grip succeeds from
# where the base stands relative to the object.
learning-problem:
  name: grip_success
  doc: Probability that a grip succeeds, from the base pose and the object pose.
  function: grip_success(robot, object)
  experience: grip_success
  features: [reach, abs_bearing, side]
  target: success
  learner:
    class: sklearn.tree.DecisionTreeClassifier
    params: {max_depth: 4, min_samples_leaf: 2, random_state: 0}
  output: probability
  min-rows: 10
