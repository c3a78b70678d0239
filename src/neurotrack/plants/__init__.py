"""Plants the closed loop can drive: the ideal model (``neurotrack.model``, integrated in
``neurotrack.simulate``) and a MuJoCo rigid-body robot (``neurotrack.plants.mujoco``)."""
