"""CT-based endoscope path planning (paper 2: He et al., "Endoscopic Path Planning in Robot-Assisted
Endoscopic Nasal Surgery", IEEE Access 2020).

Pipeline: :mod:`.loaders` (CT) -> :mod:`.grid` (eq. 1) -> :mod:`.clearance` (tip diameter, III.B.5) ->
:mod:`.search` (A*, eqs. 2-7, compiled core) -> :mod:`.smoothing` (Savitzky-Golay, eqs. 8-14) ->
:mod:`.collision` (bounding spheres, eqs. 15-21) -> :mod:`.output` (JSON/CSV, robot frame);
:mod:`.planner` runs it all, :mod:`.ct_fixture` turns the clearance field into a forbidden virtual fixture,
:mod:`.endoscopy` renders the virtual endoscopy (paper 2, IV).
"""
