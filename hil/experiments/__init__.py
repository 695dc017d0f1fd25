"""The paper's Section III experiments on the simulated bench."""
