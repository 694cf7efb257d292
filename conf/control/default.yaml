defaults:
  - schema
  - _self_
# Per joint group [kp N·m/rad, kd N·m·s/rad, torque limit N·m] for the base body; scaled by m_J / m_J(base).
gains:
  leg: [800.0, 80.0, 400.0]
  torso: [1000.0, 100.0, 500.0]
  arm: [500.0, 50.0, 200.0]
  neck: [500.0, 50.0, 150.0]
  wrist: [300.0, 30.0, 60.0]
  toe: [300.0, 30.0, 80.0]
action_scale: 0.5
