"""The lifted model of the local loop, below both design-remote and verify (docs/method.md §4.1, "Layers").

``lifting``     the dual-rate lifted pairs (A*(d), B*(d)), the output map and the remote integrator;
``modes``       the late-packet (dropout) mode and the i.i.d. modes of the mean-square analysis;
``prediction``  the plant sampled at T0 and the static offsets of the linear loop under a load;
``stability``   stability mathematics of a family of closed loops: the float Lyapunov check, the
                P-norm bound of switching products, switching and mean-square stability.

Numerics only: nothing here imports remote, certify, simulate, a stage, the CLI or io.
"""
