"""What works on the algorithms from outside them: ONNX export, tuning, comparing runs, loading a
checkpoint or run folder into a learner."""
