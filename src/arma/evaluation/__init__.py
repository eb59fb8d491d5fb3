"""Using trained checkpoints: controllable generation (``generate.py``)."""
