"""The study driver: specimens, runs, batches, results, study sets, calibration, files, bench."""
