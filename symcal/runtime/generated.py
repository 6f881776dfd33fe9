"""Placeholders for the names a generated mechanism module binds itself (never embedded).

The runtime modules of symcal.runtime are embedded verbatim into generated modules, where
these names are the module's data (templates/module.py.jinja: PARAMETERS, NOMINAL, the column
tables, the kernels ...) or the functions of the closure variant it embeds
(symcal.runtime.square or symcal.runtime.overconstrained).  Importing them from here lets every
runtime module import, lint and be read on its own; here they are all None.
"""

# The module's data (templates/module.py.jinja).
ACTUATED = None
CALIBRATION = None
HOME_ACTUATED = None
HOME_JOINTS = None
HOME_POSE = None
HOME_READING = None
JOINTS = None
NOMINAL = None
PARAMETERS = None
_ACTUATED_COLUMNS = None
_CALIBRATED_OFFSETS = None
_CALIBRATED_SLOTS = None
_ERROR_SLOTS = None
_GROUP_JOINTS = None
_GROUP_VALUES = None
_IK_PATTERNS = None
_UNKNOWN_INDEX = None
_KINDS = None
_INPUT = None
_JOINT_SLOTS = None
_KERNELS = None
_KERNEL_GROUPS = None
_LIMB_JOINTS = None
_LIMB_KEYS = None
_LIMB_PARAMETERS = None
_LINK_TABLES = None
_MEASUREMENT_FRAME = None
_MEASUREMENT_FRAME_INVERSE = None
_MOUNTING = None
_PASSIVE_COLUMNS = None
_PROBE = None
_PROBE_INVERSE = None
_S_FREE = None
_UNKNOWN = None
_WRENCH_COUNT = None
_WRENCH_ROWS = None

# The closure variant: symcal.runtime.square (six wrenches) or symcal.runtime.overconstrained.
_close_home = None
_continue = None
_inverse_transpose = None
_newton = None

# The numba backend's tables (templates/module_numba.py.jinja: the compiled kernels of the module).
_NB_FREE = None
_NB_FUNCTIONS = None
_NB_ROTATIONS = None
_NB_VALUES = None
_nb_failure = None

# A generated serial-robot module's data (templates/serial_module.py.jinja).
_HOME = None
_LINK_TABLE = None
_LOWER = None
_N = None
_REVOLUTE = None
_SIZE = None
_TOOL_OFFSET_INVERSE = None
_UPPER = None
