"""The HTML report of a calibration: one self-contained page, plots embedded as PNG.

:func:`render_report` draws (matplotlib, Agg backend) the per-pose position and
orientation residuals before and after, their histograms, the identified values
with error bars (± 1 std), the singular-value spectrum of the scaled
identification matrix, and fills ``templates/calibration_report.html.jinja``
with them and the held-out table.  The page has no external resources.
PNG metadata is stripped so that the same calibration gives the same bytes.
"""

from __future__ import annotations

import base64
import io

import numpy as np

from symcal.calibration.result import Calibration
from symcal.calibration.settings import REGROUPING_NOTE
from symcal.emit.environment import html_environment
from symcal.errors import SymcalError


#: How to install the ``report`` extra, from a package index or in a clone of the repository.
REPORT_INSTALL = "pip install 'symcal[report]' (or pip install '.[report]' in a clone)"


def _figures():
    try:
        import matplotlib

        matplotlib.use("Agg", force=True)
        import matplotlib.pyplot as plt
    except ImportError:
        raise SymcalError(f"--report needs matplotlib: {REPORT_INSTALL}") from None
    return plt


def check_report_requirements() -> None:
    """Raise the :class:`~symcal.errors.SymcalError` of :func:`render_report` without
    matplotlib now (``calibrate --report`` calls it before the fit)."""
    _figures()


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, metadata={"Software": None}, bbox_inches="tight")
    fig.clf()
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _norms(rows, sl) -> np.ndarray:
    a = np.asarray(rows, dtype=float).reshape(-1, 6)
    return np.linalg.norm(a[:, sl], axis=1)


def _residual_figures(plt, cal) -> list:
    """Per-pose residuals before and after, fitted and held out, and their histograms (position, orientation)."""
    res = cal.residuals
    po = cal.position_only
    kinds = [("position", slice(0, 3), 1e6, "µm")] + ([] if po else [("orientation", slice(3, 6), 1e6, "µrad")])
    figures = []
    for name, sl, f, unit in kinds:
        fig, ax = plt.subplots(figsize=(9, 3.2))
        nb, na = _norms(res["fit_before"], sl) * f, _norms(res["fit_after"], sl) * f
        hb, ha = _norms(res["held_out_before"], sl) * f, _norms(res["held_out_after"], sl) * f
        x = np.arange(len(nb))
        xh = np.arange(len(nb), len(nb) + len(hb))
        ax.semilogy(x, nb, "o", ms=3, color="tab:red", label="fitted, before")
        ax.semilogy(x, na, "o", ms=3, color="tab:blue", label="fitted, after")
        if len(hb):
            ax.semilogy(xh, hb, "s", ms=4, color="tab:orange", label="held out, before")
            # a held-out pose that does not close under the calibrated machine has no "after" residual
            # (metrics.held_out_failed; "before" uses the nominal closures, which every pose has)
            failed = set(cal.metrics.get("held_out_failed", []))
            xa = np.array([x for x, row in zip(xh, cal.poses["held_out"]) if row not in failed])
            if len(xa) != len(ha):
                xa = xh[:len(ha)]
            ax.semilogy(xa, ha, "s", ms=4, color="tab:green",
                        label="held out, after" + (f" ({len(hb) - len(ha)} not closed)" if len(ha) < len(hb) else ""))
        ax.set_xlabel("pose")
        ax.set_ylabel(f"|{name} residual| ({unit})")
        ax.set_title(f"Per-pose {name} residuals before and after calibration")
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)  # outside: never over the points
        ax.grid(True, which="both", alpha=0.3)
        figures.append({"title": f"Per-pose {name} residuals", "png": _png(fig)})
        plt.close(fig)

        fig, axes = plt.subplots(1, 2, figsize=(10, 3))
        comp_b = np.asarray(res["fit_before"], dtype=float).reshape(-1, 6)[:, sl].ravel() * f
        comp_a = np.asarray(res["fit_after"], dtype=float).reshape(-1, 6)[:, sl].ravel() * f
        axes[0].hist(comp_b, bins=30, color="tab:red")
        axes[0].set_title(f"{name} residual components, before")
        axes[1].hist(comp_a, bins=30, color="tab:blue")
        axes[1].set_title(f"{name} residual components, after")
        for ax in axes:
            ax.set_xlabel(unit)
        figures.append({"title": f"Histograms of the {name} residuals", "png": _png(fig)})
        plt.close(fig)
    return figures


def _value_figures(plt, params) -> list:
    """The identified values with error bars (± 1 std), lengths and angles."""
    figures = []
    for unit, f, label in (("m", 1e6, "µm"), ("rad", 1e6, "µrad")):
        ps = [p for p in params if p["unit"] == unit]
        if not ps:
            continue
        fig, ax = plt.subplots(figsize=(10, max(2.5, 0.18 * len(ps) + 1)))
        y = np.arange(len(ps))
        ax.errorbar([p["value"] * f for p in ps], y, xerr=[p["std"] * f for p in ps], fmt="o", ms=3, capsize=2)
        ax.set_yticks(y)
        ax.set_yticklabels([p["name"] for p in ps], fontsize=7)
        ax.invert_yaxis()
        ax.axvline(0, color="k", lw=0.5)
        ax.set_xlabel(f"identified value ± 1 std ({label})")
        ax.set_title(f"Identified values ({'lengths' if unit == 'm' else 'angles'}; regrouped)")
        ax.grid(True, axis="x", alpha=0.3)
        figures.append({"title": f"Identified {'lengths' if unit == 'm' else 'angles'}", "png": _png(fig)})
        plt.close(fig)
    return figures


def _spectrum_figure(plt, cal) -> dict:
    """The singular-value spectrum of the scaled identification matrix."""
    fig, ax = plt.subplots(figsize=(10, 3))
    s = np.asarray(cal.singular_values, dtype=float)
    ax.semilogy(np.arange(1, len(s) + 1), s, "o-", ms=3)
    ax.set_xlabel("index")
    ax.set_ylabel("singular value")
    ax.set_title(f"Singular values of the column-scaled identification matrix (condition number {cal.metrics['condition_number']:.3g})")
    ax.grid(True, which="both", alpha=0.3)
    figure = {"title": "Singular-value spectrum", "png": _png(fig)}
    plt.close(fig)
    return figure



def render_report(cal: Calibration) -> str:
    """The HTML page of a :class:`~symcal.calibration.result.Calibration` (a mechanism's or a serial robot's), as text."""
    plt = _figures()
    po = cal.position_only
    figures = _residual_figures(plt, cal)
    params = cal.parameters
    figures += _value_figures(plt, params)
    figures.append(_spectrum_figure(plt, cal))

    m = cal.metrics

    def um(x):
        return "–" if x is None else f"{x * 1e6:.2f}"

    held = [{"what": "position rms (µm)", "before": um(m["position_rms_before"]), "after": um(m["position_rms_after"]),
             "noise": f"{cal.noise['position'] * 1e6:.2f} per axis"}]
    if not po:
        held.append({"what": "orientation rms (µrad)", "before": um(m["orientation_rms_before"]),
                     "after": um(m["orientation_rms_after"]), "noise": f"{cal.noise['orientation'] * 1e6:.2f} per axis"})
    return html_environment().get_template("calibration_report.html.jinja").render(
        cal=cal, metrics=m, figures=figures, held=held, params=params, note=REGROUPING_NOTE,
        frame=[[f"{v:+.6f}" for v in row] for row in cal.frame.tolist()],
        probe=[f"{v:+.6f}" for v in cal.probe[:3, 3]],
        probe_frame="tool" if cal.kind == "serial" else "platform",
        params_fmt=[{"name": p["name"], "value": f"{p['value']:+.4e}", "std": f"{p['std']:.2e}", "unit": p["unit"]}
                    for p in params],
    )


__all__ = ["render_report"]
