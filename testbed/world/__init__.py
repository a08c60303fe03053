"""The world: the scenario, its state, the rulebook, observations, the batched env, and what
a policy and a message are (``protocol``, ``comms``): the bottom layer, which imports
nothing of the testbed above it. Import the modules themselves (``testbed.world.rules``);
this package's ``__init__`` loads none of them."""
