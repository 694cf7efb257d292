# @package _global_
# The population on the run clip.
defaults:
  - override /motion: run
body:
  bodies: [base, small_1, small_2, large_1, large_2]
