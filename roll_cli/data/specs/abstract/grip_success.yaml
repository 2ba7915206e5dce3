# Second level of the chain: only the geometric features, ready for the grip-success problem.
abstraction:
  name: grip_success
  source: {abstraction: grip_context}
  steps:
    - filter: "reach < 3.0"
    - features:
        reach: reach
        abs_bearing: abs_bearing
        side: "1 if bearing > 0 else -1"
        success: "1 if succeeded else 0"
