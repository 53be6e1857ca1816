"""The hopper and its physics: the USD asset, the batched Newton simulation, the motor model, graph capture,
the analytic references."""
