# The whole set-the-table plan as one hierarchical automaton: its navigations, grips and
# releases are the modes. A behaviour model (PHHA) of it predicts the plan's total
# duration and failure rate (`roll model --automaton set-table`, then
# `roll model simulate ... --compare plans/set_table.yaml`).
name: set-table-episode
automata:
  - automaton: set-table
    invariant: {plan-execution: set-the-table}
    begin: {time: fluent("timestep")}
    end: {time: fluent("timestep"), outcome: status(), failure: failure()}
    children:
      - automaton: navigation
        invariant: {plan-execution: navigate}
        begin: {start: pose(fluent("robot")), carrying: fluent("carrying")}
        end: {reached: pose(fluent("robot")), outcome: status()}
      - automaton: grip
        invariant: {plan-execution: grip}
        begin: {object: local("object"), hand: local("hand")}
        end: {outcome: status()}
      - automaton: release
        invariant: {plan-execution: release}
        begin: {object: local("object")}
        end: {outcome: status()}
