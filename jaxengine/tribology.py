"""The tribology laws, public: `import jaxengine.tribology` / `je.tribology`.

The laws live in `jaxengine.physics.tribology` (contact, journal, ring, skirt, thermal);
this module gives their public names one stable import path. Every function is pure, SI,
broadcasts over its arguments and works under jit, grad and vmap.
"""

from .physics import tribology as _laws
from .physics.tribology import *  # noqa: F403 (the laws' public names, listed in their __all__)

__all__ = list(_laws.__all__)
