"""mastic: jaw-motion kinematics for a 6-UPS mastication robot.

Pipeline, one module per stage: ``ingest`` (markers -> pose), ``kinematics``
(pose -> muscle lengths, Jacobians), ``network`` (initial guess), ``fk``
(lengths -> pose), ``bench`` (the paper's tables, measured). Everything inside
is SI (m, s, rad); files speak mm, s and degrees (see ``columns``).
"""

__version__ = "0.1.0"
