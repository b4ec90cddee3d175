# Insertion scenarios of the MimicTouch paper (appendix "Generalization Setting").
# Each names a complete diagram: `mimictouch simulate --scenario_file diagrams/insertion.yaml
# --scenario_name Default`. Fields not given keep the defaults of mimictouch_drake/scenario.py.
# The scripted insertion believes the hole is at the Default position, upright, unless a
# scenario's `script` says otherwise (eval/generalization.py's TruePoseScript tells it the truth).

Default:
  fixture: {name: hole, translation: [0.55, 0.0, 0.05]}

# The hole shifted 8 mm: the paper shifts it 0.8 cm in each of +x, -x, +y and -y. `Shift` is
# the +x case; the demos approach the hole from -x.
Shift:
  fixture: {name: hole, translation: [0.558, 0.0, 0.05]}

ShiftMinusX:
  fixture: {name: hole, translation: [0.542, 0.0, 0.05]}

ShiftPlusY:
  fixture: {name: hole, translation: [0.55, 0.008, 0.05]}

ShiftMinusY:
  fixture: {name: hole, translation: [0.55, -0.008, 0.05]}

# The hole tilted 10 and 20 degrees about the y axis (the paper tilts in +/-x): Tilt10 and
# Tilt20 lean the hole axis toward +x, Tilt10Minus and Tilt20Minus toward -x.
Tilt10:
  fixture: {name: hole, translation: [0.55, 0.0, 0.05], rpy_deg: [0.0, 10.0, 0.0]}

Tilt20:
  fixture: {name: hole, translation: [0.55, 0.0, 0.05], rpy_deg: [0.0, 20.0, 0.0]}

Tilt10Minus:
  fixture: {name: hole, translation: [0.55, 0.0, 0.05], rpy_deg: [0.0, -10.0, 0.0]}

Tilt20Minus:
  fixture: {name: hole, translation: [0.55, 0.0, 0.05], rpy_deg: [0.0, -20.0, 0.0]}

# Two-stage dense packing: a 25-degree flare (r 30 -> 22 mm), then a 20 mm cylinder, 50 mm deep.
TwoStage:
  fixture: {name: two_stage, translation: [0.55, 0.0, 0.06]}
  script: {hole_translation: [0.55, 0.0, 0.06]}

# Multi-material dense packing: a box holding rigid pens (Rigid) or tissue and sponge (Soft).
Rigid:
  fixture: {name: packing_rigid, translation: [0.55, 0.0, 0.05]}

Soft:
  fixture: {name: packing_soft, translation: [0.55, 0.0, 0.05]}

# Furniture assembly: the leg's threaded section (r 8.5 mm) into a threaded hole (r 10 mm),
# 20 mm of thread, so success asks for 18 mm of depth.
Assembly:
  fixture: {name: threaded_hole, translation: [0.55, 0.0, 0.03], success_depth: 0.018}
  script: {hole_translation: [0.55, 0.0, 0.03], insert_depth: 0.022}
