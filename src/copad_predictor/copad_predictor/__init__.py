"""CoPAD trajectory prediction: PyTorch model, training/evaluation tools and the copad_predictor node."""
