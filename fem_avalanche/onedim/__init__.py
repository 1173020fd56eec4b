"""Line problems: the steady travelling soliton (``steady``, ``banded``, ``relaxation``), its
continuation and routes (``arclength``, ``soliton``), the two members on one deposit
(``branches``) and its transverse stability (``stability``)."""
