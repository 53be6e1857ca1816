"""The power floor of the hopper: the periodic hop of least mean electrical power at a commanded forward speed and
apex height, found by differentiating through a Newton simulation of the USD hopper (issue 17, docs/OPTIMAL.md).

Simulator (``tape``): ``SolverFeatherstone`` on a ``wp.Tape``, one set of mass-matrix buffers per step, 0.25 ms
steps, the env's motor model (``hopnewton.physics.motor``'s funcs, 1 ms motor steps, throttles held for 10 ms control
steps) and rotor wrench (``hopnewton.physics.sim.rotor_wrench``), and a foot-ground contact kernel with Newton's penalty
law (damper faded in over 1 mm). The whole hop, forward and backward, is captured once as a Warp graph and
replayed: about 0.3 s per loss-and-gradient of a 0.6 s hop on one CPU core.

Problem (``problem``): per control step, s = sqrt(throttle) of the front and of the back rotor pair (the planar,
yaw- and roll-free hop), plus the apex state (pitch, pitch rate, v_x, rotor speeds). Loss: mean electrical power
over the period + penalty x (the state one period later minus the apex state, the mean speed minus the command)^2
+ a soft tilt limit. L-BFGS-B with bounds, over a continuation of penalty weights; faster hops start from slower.

Check (``replay``, ``checks``): the throttle sequence replayed open loop in ``HopperSim`` (SolverMuJoCo) through
the env's own motor kernel; the tape gradient against finite differences.
"""
