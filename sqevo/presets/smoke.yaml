# A tiny run for trying things out on a laptop CPU and for the test suite:
# a small budget and a few simulated seconds per design.
budget: 200
sim:
  duration: 5.0
