defaults:
  - schema
  - _self_
clip: run
