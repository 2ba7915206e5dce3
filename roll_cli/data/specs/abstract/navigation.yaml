# Navigation-time features (Figure 7) from the `navigation` automaton of
# specs/navigation_time.yaml: one row per successful navigate task.
abstraction:
  name: navigation
  doc: Where the robot started and where it went, whether it carried something, and how long it took.
  source:
    experience: navigation
    collect: ../navigation_time.yaml
  inputs:
    start: start@begin
    goal: goal@begin
    carrying: carrying@begin
  steps:
    - filter: "outcome == 'succeeded'"
    - features:
        duration: "t_end - t_begin"
        distance: "distance(start, goal)"
        # bearing of the goal seen from the start pose: how far the robot must turn first
        turn: "abs(angle(start, goal))"
        # yaw change from the start heading to the goal heading
        heading_change: "heading_change(start, goal)"
        # how far the robot still has to turn at the goal after driving straight to it
        final_turn: "abs(wrap_angle(pose(goal).yaw - atan2(pose(goal).y - pose(start).y, pose(goal).x - pose(start).x)))"
        carrying: "1 if carrying else 0"
        # the plan that ran: lets later links tell natural from artificial experience
        plan: plan
        start_x: "pose(start).x"
        start_y: "pose(start).y"
        goal_x: "pose(goal).x"
        goal_y: "pose(goal).y"
