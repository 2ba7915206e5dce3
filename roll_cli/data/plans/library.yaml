doc: >
  The household robot's basic plans: going to places, picking objects up, putting them
  down, and place-object (the paper's example, built from pick-up and put-down, which
  wrap the grip and release primitives).
plans:
  go-to:
    doc: >
      Drive the base to a named place or a pose. A navigation that fails because the
      person kept the way blocked (navigation-blocked) or because it ran out of time
      (navigation-timeout: the person stood in the way for long, the robot crept past
      them, or a wet floor slowed it) is driven again from where the robot stands, at
      most twice; unreachable goals and other failures are not retried.
    params: [target]
    body:
      - let: {goal: "place_pose(target) if is_place(target) else pose(target)"}
      - with-retry:
          times: 2
          on: [navigation-blocked, navigation-timeout]
          body:
            - navigate: {goal: goal}
              label: drive
      - return: goal

  pick-up:
    doc: Look for the object, then grip it with the given hand (left, right or both).
    params: [object, hand]
    body:
      - with-retry:
          times: 2
          on: [object-not-visible]
          body:
            - perceive: {type: "object_type(object)"}
              label: look
      - grip: {object: object, hand: hand}
        label: grip
      - return: object

  put-down:
    doc: Put a held object down at a goal pose; returns where it came to rest.
    params: [object, goal]
    body:
      - release: {object: object, goal: goal}
        label: release
        bind: reached
      - return: reached

  fetch:
    doc: Go to where an object stands and pick it up.
    params: {object: null, hand: "'right'"}
    body:
      - go-to: {target: "object_location(object)"}
      - pick-up: {object: object, hand: hand}

  carry:
    doc: Carry the held object to a place and put it down at a goal pose there.
    params: [object, place, goal]
    body:
      - go-to: {target: place}
      - put-down: {object: object, goal: goal}
        bind: reached
      - return: reached

  place-object:
    doc: >
      Move an object to a goal pose on some furniture: fetch it from where it stands,
      carry it to the place where the robot stands to reach the goal, put it down.
      Heavy objects (over 2 kg) are gripped with both hands.
    params: [object, goal, place]
    body:
      - let: {hand: "'both' if object_mass(object) > 2.0 else 'right'"}
      - go-to: {target: "object_location(object)"}
      - pick-up: {object: object, hand: hand}
        label: grip
      - go-to: {target: place}
      - put-down: {object: object, goal: goal}
        label: release
        bind: reached
      - return: reached
