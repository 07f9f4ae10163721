"""Networks of the Dreamer agent: conv encoder/decoder, heads, RSSM and its cells."""
from models.cells import DeterministicCell, GRUCell
from models.networks import ActionHead, ConvDecoder, ConvEncoder, DenseHead, TanhNormal
from models.rssm import RSSM, State
from models.registry import CELLS, make_cell

__all__ = ["CELLS", "DeterministicCell", "GRUCell", "make_cell", "ActionHead", "ConvDecoder",
           "ConvEncoder", "DenseHead", "TanhNormal", "RSSM", "State"]
