defaults:
  - schema
  - _self_
# Bodies of the population; env i gets bodies[i % len(bodies)]. Presets: base, small_1, small_2, large_1, large_2;
# or dicts, e.g. {height: 1.72, mass: 105, gender: male} or {betas: [0.5, 2.0]}.
bodies: [base]
# The base body B: θ = 0 there (the reference clip's actor when known).
base: base
