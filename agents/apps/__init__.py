"""Every command-line program (one module each) and its argument helpers.

``train`` (``ipd-train``/``train_population.py``), ``watch``, ``evaluate``, ``plot``,
``summarise``, ``report`` and ``reproduce``; :mod:`.arguments` (flags from dataclass fields),
:mod:`.command` (one-line errors), :mod:`.outputs` (output locations checked before the work),
:mod:`.extras` (optional dependencies named). A new command goes here.
"""
