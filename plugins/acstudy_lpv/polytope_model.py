"""The "tp-polytope" design model: a TP model with its report."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from acstudy.lpv import TPModel
from acstudy_lpv.figures import digest, markdown_table, new_figure, number, save_png
from acstudy_lpv.time_domain import (DURATION, SAMPLE_TIME, STEP_FRACTION, comparison_figure,
                                     compare, compared_outputs)

SHOWN_SINGULAR_VALUES = 8
"""Singular values per dimension listed in the report's table."""
NUMERICAL_ZERO = 1e-9
"""Kept singular values below this fraction of the largest are reported as numerically zero."""


class TPPolytopeModel(TPModel):
    """A :class:`acstudy.lpv.TPModel` that writes a report fragment."""

    def __init__(self, tp: TPModel):
        super().__init__(tp.source, tp.core, tp.weight_matrices, tp.singular_values, tp.hull,
                         tp.added_vertex, tp.row_scale, tp.col_scale)

    @classmethod
    def load(cls, directory: Path) -> TPPolytopeModel:
        return cls(TPModel.load(directory))

    def report(self, directory: Path) -> str:
        """Markdown: singular values, weighting functions (figures), the error table and the
        time-domain comparison with the source grid model (figure and table)."""
        directory = Path(directory)
        key = digest(self.core)
        sv_name = save_png(self._singular_value_figure(), directory, f"tp-{key}-sv.png")
        w_name = save_png(self._weights_figure(), directory, f"tp-{key}-weights.png")
        v_name = save_png(self._vertex_figure(), directory, f"tp-{key}-vertices.png")
        comparison = compare(self)
        time_name = save_png(comparison_figure(comparison, self), directory,
                             f"tp-{key}-time-{self.source.method}.png")
        ranks = " x ".join(f"{r} ({name})" for name, r in zip(self.names, self.ranks))
        lines = [f"TP polytopic model, hull `{self.hull}`: {ranks} = {self.n_vertices} vertex "
                 f"systems (vertex r = C-order index of (i_1, ..., i_N)).", ""]
        added = [name for name, flag in self.added_vertex.items() if flag]
        if added:
            lines += [f"The constant function was not in the span of the kept singular vectors "
                      f"along {', '.join(added)}: one weighting function (vertex) was added "
                      f"along each.", ""]
        for name, rank in zip(self.names, self.ranks):
            s = self.singular_values[name]
            kept = s[:rank - int(self.added_vertex[name])]
            zero = np.flatnonzero(kept < NUMERICAL_ZERO * s[0])
            if zero.size:
                listed = ", ".join(f"σ{k + 1}" for k in zero)
                lines += [f"Along {name} the kept {listed} {'is' if zero.size == 1 else 'are'} "
                          f"below {NUMERICAL_ZERO:g} σ1: the source has rank "
                          f"{kept.size - zero.size} there (e.g. interpolated from that many trim "
                          f"points), so the extra weighting functions add vertices but no "
                          f"accuracy.", ""]
        if not np.all(self.row_scale == 1.0) or not np.all(self.col_scale == 1.0):
            lines += ["The transformation worked on the scaled system matrix (the system-"
                      "matrix errors below are in those scaled units).", ""]
        lines += [f"![singular values]({sv_name})", "", self._singular_value_table(), "",
                  f"![weighting functions]({w_name})", "",
                  f"Vertex systems: unit-step responses of every vertex (each input to each "
                  f"output, plant units; an unstable vertex is drawn dashed up to its "
                  f"divergence), against the source at the box corners and centre.", "",
                  f"![vertex systems]({v_name})", "", self._error_table(), "",
                  self._time_text(comparison), "",
                  f"![TP and grid responses along the sweep]({time_name})", "",
                  markdown_table(["output", "reference", "grid peak", "max error",
                                  "RMS error", "max / peak", "RMS / peak"],
                                 comparison.error_rows())]
        return "\n".join(lines) + "\n"

    def _time_text(self, comparison) -> str:
        times = ["once", "twice"]
        sweeps = ", ".join(f"{name} crosses [{number(lo)}, {number(hi)}] "
                           + (times[k] if k < len(times) else f"{k + 1} times")
                           for k, (name, (lo, hi)) in enumerate(self.source.bounds.items()))
        steps = ", ".join(f"{name} {number(a)}" for name, a in zip(
            self.source.input_names, np.abs(comparison.u).max(axis=0)))
        own = self.source.method
        return (f"Time domain: the TP model and its source grid model simulated from zero "
                f"deviation along one {number(DURATION)} s scheduling trajectory ({sweeps}), "
                f"each input stepped up and back in turn by {number(100 * STEP_FRACTION)} % "
                f"of its scaling magnitude ({steps}); exact matrix exponential per "
                f"{number(SAMPLE_TIME)} s sample. Errors in plant units against the grid "
                f"interpolated linearly between its grid points, as the TP weighting functions "
                f"are (the truncation error alone)"
                + (f", and against the grid in its own `{own}` interpolation (adds the "
                   f"difference between the two interpolations)" if own != "linear" else "")
                + ":")

    def _singular_value_table(self) -> str:
        count = min(SHOWN_SINGULAR_VALUES, max(s.size for s in self.singular_values.values()))
        header = ["parameter", "kept"] + [f"σ{k + 1}/σ1" for k in range(count)]
        rows = []
        for name, rank in zip(self.names, self.ranks):
            s = self.singular_values[name]
            relative = [number(v / s[0]) for v in s[:count]] + [""] * (count - min(count, s.size))
            kept = rank - int(self.added_vertex[name])
            rows.append([name, str(kept)] + relative)
        return markdown_table(header, rows)

    def _error_table(self) -> str:
        error = self.error()
        relative = error.relative()
        rows = [[label, number(getattr(error, key)), number(relative[key])]
                for label, key in (("grid points, max", "grid_max"),
                                   ("grid points, mean", "grid_mean"),
                                   (f"{error.n_random} random points, max", "random_max"),
                                   (f"{error.n_random} random points, mean", "random_mean"))]
        return ("Approximation error ‖S_TP(p) − S_grid(p)‖₂ of the system matrix "
                f"(relative to max ‖S_grid‖₂ = {number(error.scale)}):\n\n"
                + markdown_table(["where", "absolute", "relative"], rows))

    def _singular_value_figure(self):
        figure = new_figure(4.2 * len(self.names), 3.2)
        for ax, name, rank in zip(figure.subplots(1, len(self.names), squeeze=False)[0],
                                  self.names, self.ranks):
            s = self.singular_values[name]
            kept = rank - int(self.added_vertex[name])
            index = np.arange(1, s.size + 1)
            positive = s > 0
            ax.semilogy(index[positive], s[positive], "o", mfc="none", color="0.5",
                        label="discarded")
            ax.semilogy(index[:kept], s[:kept], "o", color="C0", label="kept")
            ax.set_xlabel("index")
            ax.set_ylabel("singular value")
            ax.set_title(f"mode {name}")
            ax.legend(fontsize="small")
        return figure

    def _vertex_figure(self):
        """Step responses of the vertex systems (C0-C8...) and of the source grid model at the
        box's corners and centre (black), one panel per (output, input)."""
        from scipy.signal import lsim
        source = self.source
        outputs = compared_outputs(self)
        m = source.dims.n_inputs
        figure = new_figure(3.2 * m, 2.4 * len(outputs))
        axes = figure.subplots(len(outputs), m, squeeze=False)
        slowest = min(np.min(np.abs(np.linalg.eigvals(np.asarray(v.statespace().A)).real))
                      for v in self.vertices)
        time = np.linspace(0.0, min(5.0 / max(slowest, 1e-3), 600.0), 300)
        bounds = list(source.bounds.values())
        corners = [list(c) for c in np.array(np.meshgrid(*bounds, indexing="ij")).reshape(
            len(bounds), -1).T] + [[(lo + hi) / 2 for lo, hi in bounds]]
        systems = [(v, f"C{r % 10}", "-", f"vertex {r}") for r, v in enumerate(self.vertices)]
        systems += [(source.evaluate(c), "k", ":", "source" if k == 0 else None)
                    for k, c in enumerate(corners)]
        for matrices, colour, style, label in systems:
            system = matrices.statespace()  # standard form for a descriptor model
            A, B, C, D = (np.asarray(M) for M in (system.A, system.B, system.C, system.D))
            unstable = np.max(np.linalg.eigvals(A).real) > 0
            for j in range(m):
                u = np.zeros((time.size, m))
                u[:, j] = 1.0
                y = lsim((A, B, C[outputs], D[outputs]), u, time)[1].reshape(time.size, -1)
                for i in range(len(outputs)):
                    axes[i, j].plot(time, y[:, i], color=colour,
                                    ls="--" if unstable else style, lw=0.9,
                                    label=label if (i, j) == (0, 0) else None)
        for i, row in enumerate(outputs):
            for j in range(m):
                axes[i, j].set_title(f"{source.input_names[j]} -> {source.output_names[row]}",
                                     fontsize="small")
                axes[i, j].set_xlabel("time [s]")
        axes[0, 0].legend(fontsize="xx-small", ncol=2)
        return figure

    def _weights_figure(self):
        figure = new_figure(4.2 * len(self.names), 3.2)
        for n, (ax, name) in enumerate(zip(figure.subplots(1, len(self.names),
                                                           squeeze=False)[0], self.names)):
            lo, hi = self.source.bounds[name]
            x = np.linspace(lo, hi, 400)
            weights = self.axis_weights(name, x)
            for j in range(weights.shape[1]):
                ax.plot(x, weights[:, j], label=f"w{n + 1},{j + 1}")
            ax.set_xlabel(name)
            ax.set_ylabel("weight")
            ax.set_title(f"weighting functions along {name}")
            ax.legend(fontsize="x-small")
        return figure
