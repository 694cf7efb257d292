defaults:
  - schema
  - _self_
clip: run
# For motion files (null: detected from the file; see docs/MOTION.md):
unit: null        # m, cm, mm, inch, cmu or metres per unit
up: null          # the file's up axis: x, y, z, -x, -y, -z
forward: null     # the file's forward axis
joint_map: null   # JSON/YAML file {file joint: canonical body}
