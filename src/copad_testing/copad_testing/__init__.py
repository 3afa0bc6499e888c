"""pytest plugin for integration-testing a stack against the CoPAD nodes."""
