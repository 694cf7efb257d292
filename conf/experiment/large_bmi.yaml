# @package _global_
# Base body and the two high-BMI actors.
body:
  bodies: [base, large_1, large_2]
