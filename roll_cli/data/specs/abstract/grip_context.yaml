# One row per grip inside a place-object episode (specs/place.yaml), with the place's own
# data joined in: the intermediate experience for learning about gripping.
abstraction:
  name: grip_context
  doc: Each grip with where the base stood relative to the object, and the arm the place episode used.
  source:
    experience: place
    collect: ../place.yaml
  inputs:
    robot: robot@begin
    object: object@begin
    # place.yaml records used-arm at the end of the episode: place-object binds its hand
    # with a let after the task began, so at begin there is no hand to read yet
    arm: parent/used-arm@end
  steps:
    - join: {mode: grip, take: each}
    - features:
        succeeded: "outcome == 'succeeded'"
        grip_time: "t_end - t_begin"
        reach: "distance(robot, object)"
        # where the object lies seen from the base: ahead (0) or to the side (+-pi/2)
        bearing: "angle(robot, object)"
        abs_bearing: "abs(angle(robot, object))"
        left_arm: "1 if arm == 'left' else 0"
