"""Emission: Jinja drivers that turn derivation results into files.

* :mod:`symcal.emit.environment` — the one shared Jinja environment factory
  (LaTeX and Python flavours) and the LaTeX escape filter;
* :mod:`symcal.emit.latex` — the paper's Table 1 for a mechanism or limbs;
* :mod:`symcal.emit.module` — generated Python modules of a mechanism (the record and its
  rendering), with :mod:`~symcal.emit.kernels` (the twist kernels printed from sympy),
  :mod:`~symcal.emit.calibrated` (calibration.json for ``--calibration``) and
  :mod:`~symcal.emit.literals`; :mod:`symcal.emit.serial_module` for serial robots.  The static
  code of generated modules lives in :mod:`symcal.runtime`, embedded verbatim.
* :mod:`symcal.emit.serial_table` — the table of a serial robot; :mod:`symcal.emit.report` — the HTML
  report of a calibration.

Templates live in the top-level ``templates/`` folder (shipped as
``symcal.templates``); no code or LaTeX is built by string concatenation.
"""
