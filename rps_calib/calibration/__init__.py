"""Measurement campaigns and what is computed from them.

Subpackages by concept, each importing only the ones before it (``test/test_layering.py``):

- :mod:`~rps_calib.calibration.campaign`: records, noise, imperfections, the procedure,
  the simulated machine and campaign;
- :mod:`~rps_calib.calibration.accuracy`: the score against a truth, the predicted
  accuracy, held-out verification;
- :mod:`~rps_calib.calibration.identification`: the identification of the 21 parameters;
- :mod:`~rps_calib.calibration.quality`: noise qualification, model adequacy, acceptance;
- :mod:`~rps_calib.calibration.planning`: pose designs and calibrating to a target;
- :mod:`~rps_calib.calibration.studies`: the Monte Carlo studies.

The public names are importable from here (``from rps_calib.calibration import identify``),
loaded when first used so that importing one subpackage does not import them all. Builds
on :mod:`rps_calib.model` only; no ROS package.
"""
import importlib

#: Public name -> the module (under ``rps_calib.calibration``) that defines it.
PUBLIC = {
    **dict.fromkeys(('HOME', 'POSE', 'MeasurementSet', 'PoseDesign'),
                    'campaign.measurements'),
    'NoiseModel': 'campaign.noise',
    **dict.fromkeys(('Imperfections', 'ActuatorState'), 'campaign.imperfections'),
    'simulate_campaign': 'campaign.simulation',
    'ProbeSettings': 'campaign.procedure',
    **dict.fromkeys(('score_model', 'score_imperfect_model'), 'accuracy.evaluation'),
    **dict.fromkeys(('Posterior', 'predict_max_error'), 'accuracy.prediction'),
    **dict.fromkeys(('HoldoutResiduals', 'holdout_residuals'), 'accuracy.verification'),
    **dict.fromkeys(('identify', 'IdentificationOptions', 'CalibrationDataError'),
                    'identification.estimate'),
    'identify_leg_scale': 'identification.leg_scale',
    **dict.fromkeys(('Qualification', 'qualify', 'run_qualification'),
                    'quality.qualification'),
    **dict.fromkeys(('make_design', 'random_design', 'optimal_design'), 'planning.design'),
    'calibrate_to_target': 'planning.sequential',
}
__all__ = sorted(PUBLIC)


def __getattr__(name):
    """The public ``name``, imported from its module on first use (PEP 562)."""
    try:
        module = PUBLIC[name]
    except KeyError:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}') from None
    value = getattr(importlib.import_module(f'{__name__}.{module}'), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(PUBLIC))
