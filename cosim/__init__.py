"""rov-ftc-fmu co-simulation master: runs ROVPlant.fmu and ROVController.fmu (FMI 2.0 CS) with fmpy.

Entry points: :class:`cosim.master.Master`, :func:`cosim.run.simulate`, the ``rov-cosim`` CLI.
"""

__version__ = "0.1.0"
