defaults:
  - schema
  - _self_
clip: walk
