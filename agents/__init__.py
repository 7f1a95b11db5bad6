"""Training and evaluation of RL agents on forearm_push (not part of the wheel; needs
``pip install .[agents]``): ``python -m agents.train`` and ``python -m agents.evaluate``."""
