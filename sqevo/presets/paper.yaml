# The paper's protocol (docs/paper.md §4-5): 10,000 evaluated designs, 20 simulated minutes each.
# These equal the defaults; the preset exists so a run can say so explicitly.
budget: 10000
sim:
  duration: 1200.0
