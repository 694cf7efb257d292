# @package _global_
# The base body only.
body:
  bodies: [base]
