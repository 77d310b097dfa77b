# The demo plant: two inspection stations (the IIIR cell's twin) that take over each other's
# parts, and one pick station (Kwon's conveyor cell's twin); insp2 is equipped to run the pick
# cell too, and takes its steps over when pick1 does not serve. Each part is inspected, then
# picked. Everything listens on 127.0.0.1 only. The secrets (passwords, certificates)
# are generated in .secrets/ beside this file at first use and never committed.
stations:
  - name: insp1
    endpoint: opc.tcp://127.0.0.1:48401/iiir/
    cell: inspect
    variables: {area_error_percent: 0.0}
    signals: {door_open: false}
    supervise: {mode: periodic, interval_ms: 100}
  - name: insp2
    endpoint: opc.tcp://127.0.0.1:48402/iiir/
    cell: inspect
    can_run: [pick]
    variables: {area_error_percent: 0.0}
    signals: {door_open: false}
    supervise: {mode: periodic, interval_ms: 100}
  - name: pick1
    endpoint: opc.tcp://127.0.0.1:48403/iiir/
    cell: pick
    signals: {vacuum_ok: true}
    supervise: {mode: permanent}
rules:
  - name: station lost
    when: station.link == "lost"
    do: [{action: log}, {action: takeover}]
  - name: station stalled
    when: station.link == "stalled"
    do: [{action: Kill, args: 0}, {action: takeover}]
  - name: station fault
    when: station.fault
    do: [{action: Abort}, {action: takeover}, {action: Call, program: reset}]
  - name: malformed values
    when: station.malformed and station.link == "up"
    do: [{action: Detach}, {action: takeover}]
batch:
  parts: 6
  route: [inspect, pick]
security:
  policy: Basic256Sha256_SignAndEncrypt
  users: {supervisor: supervisor, viewer: viewer}
  secrets: .secrets
supervisor:
  keepalive_ms: 250
  stall_s: 2.0
