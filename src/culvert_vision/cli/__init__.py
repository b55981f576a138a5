"""The ``culvert-vision`` console script: one Typer app, one module per subsystem's commands.

Each ``cli/<area>.py`` has ``register(app)``; heavy imports happen inside the commands so that
``culvert-vision --help`` stays fast and a missing extra gives a clear message.
"""
