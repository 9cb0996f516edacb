"""Phase codes of a controller-rate sample (controller.csv column `phase`, result.npz
`controller_phase`), in a module of their own so that the plots read them without
importing the controller's SciPy and toppra.
"""

APPROACH, PATH, RAMP = 0, 1, 2
PHASE_NAMES = {APPROACH: "approach from q0", PATH: "path", RAMP: "path, ramping from/to rest"}
