"""The closed loop as a contract: what the generated whole-run C and the simulator share.

Owns `structure` (`LoopStructure`, what changes the generated step, and the
named layouts of its state, per-step inputs, constants and outputs, and of
the joint-reference point maps), `layout` (`Layout`: names and widths ->
slices, split and join), `metrics` (every metric of a run declared once,
`Metrics`) and `graph` (the step, the ODE right-hand side, the joint
reference and the PID laws as CasADi graphs). ``derive/`` prints the
generated C from these; ``sim/`` runs it; the C export prints the PID laws.
Controller modes are `..choices.ControllerMode`.

May import `..model` and the ground (`..errors`, `..choices`): below the
simulation and beside nothing it feeds.
"""
