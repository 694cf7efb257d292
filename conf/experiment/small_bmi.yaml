# @package _global_
# Base body and the two low-BMI actors.
body:
  bodies: [base, small_1, small_2]
