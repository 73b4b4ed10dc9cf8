"""Control math only, no I/O: projection (eq. 3-5), estimators (eq. 34-44), DIARC / IARC /
DARC / PID laws, trajectories."""
