# @package _global_
# The shape physiology with the stride pace (docs/PHYSIOLOGY.md §9): the clip rate ρ the body chooses is its
# cadence, and its stride shortens with it (step length ∝ speed^0.42, Kuo 2001), every joint's excursion and
# the knee's flexion scaled toward straight; the effort is paid per second, so a body whose muscles work near
# their limit gains by a slower, straighter-kneed walk.
# `python train.py +experiment=range physiology=stride`
env:
  pace: stride
reward:
  effort_per: second
