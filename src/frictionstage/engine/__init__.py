"""The compiled engine: the numbers it reads, the templates it compiles, the compiler.

- :mod:`~frictionstage.engine.layout`: the one table of named slots (state layout, packed
  parameters, modes, events, contact kinds, statuses);
- :mod:`~frictionstage.engine.model`: the right-hand sides (thesis and general model) and
  the contact functions, as templates;
- :mod:`~frictionstage.engine.freeflight`: the closed-form solution while no tip touches;
- :mod:`~frictionstage.engine.dop853`: the Runge-Kutta step, its error norm, the dense
  output and the roots on it;
- :mod:`~frictionstage.engine.events`: contact and stick-slip event location and the mode
  switch;
- :mod:`~frictionstage.engine.integrate`: the stepping loop (free flight, steps, events,
  samples), its named tuples and its workspace;
- :mod:`~frictionstage.engine.kernels`: what the loop knows of a model's shape (its
  layout's offsets, switches and the addresses of its compiled kernels);
- :mod:`~frictionstage.engine.core`: compiles the loop once for every model, and each
  shape's model, and caches them on disk.

The engine knows friction laws and drives only through their kernels and packed
parameters, and external equations (the bond graph's) only as a value with a compiled
right-hand side; :class:`frictionstage.stepping.Stepper` is its interface.
"""
