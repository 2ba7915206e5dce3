doc: >
  Grips in two contexts from the same place at the counter: `reachable-grip` grips a cup
  on the counter (in reach) and puts it back; `stretch-grip` grips the pasta in the
  cupboard from there (out of reach: grip-out-of-reach). The agenda must find the
  grips of `stretch-grip`.
imports: [../../../plans/library.yaml]
plans:
  grip-practice:
    params: {rounds: 6}
    body:
      - go-to: {target: "'counter'"}
      - loop:
          times: rounds
          body:
            - reachable-grip: {}
            - stretch-grip: {}

  reachable-grip:
    body:
      - go-to: {target: "'counter'"}
      - grip: {object: "'cup-1'", hand: "'right'"}
      - release: {object: "'cup-1'", goal: "place_offset('counter', 0.57, 0.25)"}

  stretch-grip:
    body:
      - go-to: {target: "'counter'"}
      - try-in-order:
          - grip: {object: "'pasta'", hand: "'right'"}
          - wait: 0.1
