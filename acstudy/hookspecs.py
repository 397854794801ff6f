"""The plugin hook specifications (pluggy project "acstudy").

A plugin is a module registered under the ``acstudy`` entry-point group that implements any of
these hooks with ``@acstudy.hookimpl``. Each hook receives ``register``, a callable::

    register(name, factory, *, params=None, summary="", signals=None, provides=None)

name: the component's name in study files (unique per kind across all plugins);
factory: builds the component (signatures below); params: a pydantic model validating the
component's ``params`` table in the study file (its fields typed ``acstudy.ModelRef`` name design
models the component needs, ``acstudy.EstimatorRef`` the estimators a controller uses);
summary: one line for ``acstudy plugins``; signals (plants only): ``signals(params) ->
PlantSignals``, so that validating a study does not build the plant; provides (model builders
only): the capability Protocols its models satisfy (classes or names, e.g. ``("LpvGridModel",
"TrimScaledModel")``), checked against ``ModelRef[...]`` fields without building the model.

factory, params and signals may be ``"package.module:attribute"`` strings, imported when the
component is first used: the hook module then stays cheap to import, and ``acstudy plugins``
and ``acstudy validate`` stay fast. A distribution may also declare the names it registers, so
that its plugin is imported only when one of them is used::

    [project.entry-points."acstudy.controllers"]     # also acstudy.plants, .model_builders,
    my-lqr = "my_package"                            # .estimators, .signals, .metrics

A hook that raises is reported (``acstudy plugins``) and skipped; the plugin's other hooks
still register. Reference: docs/protocols.md.
"""

import pluggy

hookspec = pluggy.HookspecMarker("acstudy")
hookimpl = pluggy.HookimplMarker("acstudy")
"""Marks a plugin module's hook implementations (re-exported as ``acstudy.hookimpl``)."""


@hookspec
def acstudy_register_plants(register):
    """Register plants: ``factory(params) -> Plant``."""


@hookspec
def acstudy_register_model_builders(register):
    """Register design-model builders: ``factory(params) -> ModelBuilder``."""


@hookspec
def acstudy_register_controllers(register):
    """Register controllers: ``factory(params, context: ControllerContext) -> Controller``."""


@hookspec
def acstudy_register_estimators(register):
    """Register estimators: ``factory(params, context: EstimatorContext) -> Estimator``.

    The factory designs at ``context.point``; a study declares ``[estimators.NAME]`` tables and a
    controller names one in a params field typed ``acstudy.EstimatorRef``.
    """


@hookspec
def acstudy_register_signals(register):
    """Register signal kinds: ``factory(params, context: SignalContext) -> SignalSource``.

    A SignalSource maps time (s, float or numpy array) to values of the same shape.
    """


@hookspec
def acstudy_register_metrics(register):
    """Register metrics: ``factory(params) -> Metric``.

    A Metric is ``metric(run: RunTrace) -> list[MetricValue]`` (see ``acstudy.metrics``).
    """
