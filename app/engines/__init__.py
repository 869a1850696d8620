"""Pluggable back ends per role. `catalog` names them; `base` gives the contracts; `load` builds one."""
