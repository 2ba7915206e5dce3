# Built in: the robot's driven path, for `roll world show --run`. `roll run` and `roll
# collect` attach it (`--no-trace` leaves it off); it is an ordinary experience automaton anchored on the
# run's root task, sampling the robot's pose at 2 Hz of simulated time.
name: robot-path
automata:
  - automaton: robot-path
    invariant: {task-path: "/*"}
    interval:
      rate: 2
      data:
        robot-path: pose(fluent("robot"))
