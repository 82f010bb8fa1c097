"""Built-in models: `viv`, the variable-inertia vehicle of the paper."""

from . import viv as viv
