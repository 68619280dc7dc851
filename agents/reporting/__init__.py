"""The report of a grid of population runs (``ipd-report``): Table 1, both forms of every figure
with intervals, behaviour, the figures and the rendered motion strips. A new figure goes in
:mod:`.figures`; the command line is :mod:`agents.apps.report`.
"""
