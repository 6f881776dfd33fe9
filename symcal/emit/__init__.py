"""Emission: Jinja drivers that turn derivation results into files.

* :mod:`symcal.emit.environment` — the one shared Jinja environment factory
  (LaTeX and Python flavours) and the LaTeX escape filter;
* :mod:`symcal.emit.latex` — the paper's Table 1 for a mechanism or limbs;
* :mod:`symcal.emit.serial_table` — the table of a serial robot;
* :mod:`symcal.emit.module`, :mod:`symcal.emit.serial_module` — generated Python modules
  (the static code they embed is :mod:`symcal.runtime`);
* :mod:`symcal.emit.report` — the HTML report of a calibration.

Templates live in the top-level ``templates/`` folder (shipped as
``symcal.templates``); no code or LaTeX is built by string concatenation.
"""
