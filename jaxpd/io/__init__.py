"""Output files: the HDF5 run file, the sweep file, and the XDMF sidecar for ParaView."""

from jaxpd.io.hdf5 import RunData as RunData
from jaxpd.io.hdf5 import read as read
from jaxpd.io.sweep_file import SweepData as SweepData
from jaxpd.io.sweep_file import read_sweep as read_sweep
from jaxpd.io.xdmf import write_xdmf as write_xdmf
