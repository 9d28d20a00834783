# The paper's multiple-crossing trajectory (§VI-D, Fig. 5): A-B-A-B-A-C-D-A-F-E-A, 8 Type 2 crossings.
name: paper
waypoints:            # [x, y] in metres; the first is the start
  - [0.0, 0.15]       # A
  - [0.0, 0.035]      # B
  - [0.0, 0.15]       # A
  - [0.0, 0.035]      # B
  - [0.0, 0.15]       # A
  - [-0.025, 0.025]   # C
  - [-0.025, 0.125]   # D
  - [0.0, 0.15]       # A
  - [0.025, 0.025]    # F
  - [0.025, 0.125]    # E
  - [0.0, 0.15]       # A
segment_duration_s: 0.4
controller: multi
