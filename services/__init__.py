"""The services: the shell every service runs in (`runtime/`: the service base and the buses) and
the science (`perception/`, `memory/`, `arm/`, `gaze/`; `models.py`: the learnt models they load).
The science knows neither the orchestrator nor any driver (docs/architecture.md, 'The layers')."""
