# @package _global_
# All five bodies of the paper in one policy.
body:
  bodies: [base, small_1, small_2, large_1, large_2]
