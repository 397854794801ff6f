"""The "jacobian-grid" design model: a dense grid LPV model plus the trim points behind it."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from acstudy.lpv import GridLPV
from acstudy_lpv.figures import digest, markdown_table, new_figure, number, save_png
from acstudy_lpv.trim_record import TrimRecord


class JacobianGridModel(GridLPV):
    """A GridLPV (the dense grid) that also carries its :class:`TrimRecord`.

    Saved as the GridLPV files plus ``trim/`` (trim-grid Jacobians and operating points).
    """

    def __init__(self, grid: GridLPV, trim: TrimRecord):
        blocks = grid.matrices
        super().__init__(grid.axes, blocks.A, blocks.B, blocks.C, blocks.D, Bd=blocks.Bd,
                         Dd=blocks.Dd, E=blocks.E, method=grid.method, **grid.signal_names())
        self.trim = trim

    def save(self, directory: Path) -> None:
        super().save(directory)
        self.trim.save(Path(directory) / "trim")

    @classmethod
    def load(cls, directory: Path) -> JacobianGridModel:
        return cls(GridLPV.load(directory), TrimRecord.load(Path(directory) / "trim"))

    def typical_variation(self) -> dict[str, float]:
        """Signal name -> typical variation over the trim points (TrimScaledModel)."""
        return self.trim.typical_variation()

    def report(self, directory: Path) -> str:
        """Markdown: envelope figure (trim points, dense grid, inputs) and the trim table."""
        directory = Path(directory)
        figure_name = save_png(self._figure(), directory,
                               f"jacobian-grid-{digest(self.system_tensor)}.png")
        trim_shape = self.trim.model.grid_shape
        dense = " x ".join(f"{n} {name}" for name, n in zip(self.names, self.grid_shape))
        lines = [
            "Jacobian-linearized grid LPV model: "
            f"{' x '.join(str(n) for n in trim_shape)} trim points over "
            + ", ".join(f"{name} in [{number(lo)}, {number(hi)}] {self.trim.unit(name)}"
                        for name, (lo, hi) in self.bounds.items())
            + f", interpolated ({self.method}) onto {dense}; {self.dims.n_states} states, "
            f"{self.dims.n_inputs} inputs, {self.dims.n_outputs} outputs, "
            f"{self.dims.n_disturbances} disturbances"
            + (", descriptor form." if self.dims.descriptor else "."),
            "", f"![trim points and inputs over the envelope]({figure_name})", "",
            self._table()]
        return "\n".join(lines) + "\n"

    def _table(self) -> str:
        trim = self.trim
        inputs, outputs = trim.names["inputs"], trim.names["outputs"]
        header = (["#"] + [f"{n} [{trim.unit(n)}]" for n in outputs + inputs]
                  + ["slowest pole [1/s]", "fastest pole [1/s]"])
        rows = []
        for k, index in enumerate(np.ndindex(trim.model.grid_shape)):
            point = [axis[i] for axis, i in zip(trim.model.axes.values(), index)]
            poles = trim.model.frozen(point).poles()
            values = [trim.values["outputs"][index][j] for j in range(len(outputs))]
            values += [trim.values["inputs"][index][j] for j in range(len(inputs))]
            rows.append([str(k + 1)] + [number(v) for v in values]
                        + [number(poles.real.max()), number(poles.real.min())])
        return markdown_table(header, rows)

    def _figure(self):
        trim, names = self.trim, self.names
        inputs = trim.names["inputs"]
        figure = new_figure(4.0 * (1 + len(inputs)), 3.4)
        axes = figure.subplots(1, 1 + len(inputs), squeeze=False)[0]
        first = names[0]
        second = names[1] if len(names) > 1 else None
        envelope = axes[0]
        if second is None:
            envelope.plot(self.axes[first], np.zeros(self.grid_shape[0]), ".", color="0.7",
                          label="dense grid")
            envelope.plot(trim.value(first).ravel(), np.zeros(trim.value(first).size), "o",
                          label="trim points")
            envelope.set_yticks([])
        else:
            dense = self.grid_points()
            envelope.plot(dense[:, 0], dense[:, 1], ".", color="0.7", ms=3, label="dense grid")
            envelope.plot(trim.value(first).ravel(), trim.value(second).ravel(), "o",
                          label="trim points")
            (lo0, hi0), (lo1, hi1) = self.bounds[first], self.bounds[second]
            envelope.plot([lo0, hi0, hi0, lo0, lo0], [lo1, lo1, hi1, hi1, lo1], "k-", lw=0.8)
            envelope.set_ylabel(f"{second} [{trim.unit(second)}]")
        envelope.set_xlabel(f"{first} [{trim.unit(first)}]")
        envelope.set_title("envelope")
        envelope.legend(fontsize="small")
        # inputs along the first scheduling parameter, one line per combination of the others
        lines = trim.model.grid_shape[1:]
        for ax, name in zip(axes[1:], inputs):
            values = trim.value(name).reshape(trim.model.grid_shape[0], -1)
            x = trim.value(first).reshape(trim.model.grid_shape[0], -1)
            for column, index in enumerate(np.ndindex(lines)):
                label = ", ".join(f"{n} = {number(trim.model.axes[n][i])}"
                                  for n, i in zip(names[1:], index)) or None
                ax.plot(x[:, column], values[:, column], "o-", label=label)
            ax.set_xlabel(f"{first} [{trim.unit(first)}]")
            ax.set_ylabel(f"{name} [{trim.unit(name)}]")
            ax.set_title(f"trim input {name}")
            if len(names) > 1:
                ax.legend(fontsize="x-small")
        return figure
