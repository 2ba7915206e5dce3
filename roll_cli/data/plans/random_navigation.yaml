doc: >
  Artificial experience: N navigation tasks to generated goals, in RoLL's sampling modes
  (random within ranges, covering a grid at an interval, a predefined list). A task that
  fails does not stop the run.
imports: [library.yaml]
plans:
  random-navigation:
    doc: >
      mode 'random': n goals uniformly from the free space (within x_range/y_range when
      given); 'grid': the free grid points at interval `step` (at most n); 'list': the
      given poses (at most n).
    params: {n: 30, mode: "'random'", step: 1.0, poses: "[]", x_range: null, y_range: null}
    body:
      - let:
          i: 0
          targets: "grid_free_poses(step) if mode == 'grid' else poses"
      - if:
          cond: "mode not in ['random', 'grid', 'list']"
          then:
            - fail: {class: bad-argument, message: "mode must be random, grid or list"}
      - loop:
          while: "i < n and (mode == 'random' or i < len(targets))"
          body:
            - try-in-order:
                - go-to:
                    target: >-
                      targets[i] if mode != 'random' else
                      (random_free_pose() if x_range == null and y_range == null else
                       random_free_pose_in(x_range, y_range))
                - wait: 0.1
            - set: {i: "i + 1"}
      - return: i
