# A household run in the kitchen: navigation before, during and after cleaning one zone.
imports: [../../../plans/clean_floor.yaml]
plans:
  household:
    body:
      - go-to: {target: "'table-east'"}
      - clean-floor: {zones: "['floor-a']"}
      - go-to: {target: "'table'"}
