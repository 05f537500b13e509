# The diff_drive preset with its front sector at the strategies' "blocked" trigger
# (roomba_sim.diff_strategies: front +-25 deg, 0.55 m) instead of 60 deg and 0.5 m.
# A validation-only check (docs/diff_drive.md, "The alphabet"); no model uses it.
name: diff_drive_front_055
percepts:
  sectors:
    - {name: front, centre_deg: 0, width_deg: 50, thresholds: [0.55, 1.0]}
    - {name: left, centre_deg: 90, width_deg: 120, thresholds: [0.6]}
    - {name: right, centre_deg: 270, width_deg: 120, thresholds: [0.6]}
    - {name: back, centre_deg: 180, width_deg: 60, thresholds: [0.5]}
actions: {kind: diff_drive, linear_deadband: 0.02, angular_deadband: 0.1,
          linear_speed: 0.2, angular_speed: 0.8}
