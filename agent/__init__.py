"""The pilot: the thesis task over the MAVLink link, DDPG, a classical PD baseline, train/fly CLIs."""
