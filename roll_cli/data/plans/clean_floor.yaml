doc: >
  Clean the floor: wipe floor zones one after the other, which makes them wet for a
  while, and drive between them (navigation on a wet floor accelerates less and slips).
imports: [library.yaml]
plans:
  clean-floor:
    params: {zones: "zone_names()"}
    body:
      - for-each:
          var: zone
          in: zones
          body:
            - go-to: {target: "zone_pose(zone)"}
            - wipe: {zone: zone}
              label: wipe
            - go-to: {target: "'table'"}
      - go-to: {target: "'door'"}
