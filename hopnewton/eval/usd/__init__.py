"""Time-sampled USD of a rollout: the hopnewton writer and the one through Newton's ViewerUSD."""
