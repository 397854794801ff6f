"""The conformance suite: contract checks for every kind of component, in the style of
scikit-learn's ``check_estimator`` and gymnasium's ``check_env``.

``plant_checks``, ``controller_checks``, ``estimator_checks``, ``model_builder_checks``,
``signal_checks`` and ``metric_checks`` yield named ``Check`` objects; calling one runs it and
raises AssertionError naming the broken rule. Each carries capability tags (``"plant"``,
``"linearize"``, ``"simulator"``, ``"modes"``, ``"measurements"``, ``"slow"`` ...) so a test suite
can select or mark them::

    import pytest
    from acstudy.testing import plant_checks

    @pytest.mark.parametrize("check", plant_checks(MyPlant(), {"y": 1.0}), ids=str)
    def test_my_plant(check):
        check()

``check_plant``, ``check_controller``, ``check_estimator``, ``check_model_builder``,
``check_signal`` and ``check_metric`` run all checks of one component. ``closed_loop`` runs a
controller (and estimators) on a plant as a study's run would, without a study file.
"""

from acstudy.testing.check import Check
from acstudy.testing.controllers import check_controller, controller_checks
from acstudy.testing.estimators import check_estimator, estimator_checks
from acstudy.testing.models import check_model_builder, model_builder_checks
from acstudy.testing.plants import check_plant, plant_checks
from acstudy.testing.runs import closed_loop
from acstudy.testing.signals import check_metric, check_signal, metric_checks, signal_checks

__all__ = [
    "Check", "check_controller", "check_estimator", "check_metric", "check_model_builder",
    "check_plant", "check_signal", "closed_loop", "controller_checks", "estimator_checks",
    "metric_checks", "model_builder_checks", "plant_checks", "signal_checks",
]
