"""The estimators as a library (host, numpy only): state layout, process model, fusion horizon,
output predictor, the EKF, UKF and particle filter, the thesis' filter, baselines, the registry
that names them, and a runner that feeds any of them a stream of inputs. Nothing here does I/O or
imports the rest of pi/ but its settings tables."""
