"""The programs built on the core (the faces): the ``autarep`` command line, the dashboard,
``reproduce``, ``sweep``, ``bench`` and their helpers. The core (model, backend, controllers,
observers, loop, session, safety, config, experiment) imports nothing from here."""
