"""LCM message types: the published lab's ``itmessage.vector_t`` (what robots broadcast) and our
``swarmguard_lcm.flags_t`` (what ``swarmguard watch`` decides) and ``swarmguard_lcm.trust_t``
(how far it trusts each robot, with the trust defence). The ``.lcm`` files beside this
one are the sources; the packages are what ``lcm-gen -p`` makes of them (regenerate with
``lcm-gen -p --ppath . *.lcm`` here; a test checks they agree) and need no LCM library.
"""

from swarmguard.bridge.lcmtypes.itmessage import vector_t
from swarmguard.bridge.lcmtypes.swarmguard_lcm import flags_t, trust_t

__all__ = ["flags_t", "trust_t", "vector_t"]
