"""Networks of the Dreamer agent: conv encoder/decoder, heads, RSSM and its cells."""
from models.cells import DeterministicCell, GRUCell, make_cell
from models.networks import ActionHead, ConvDecoder, ConvEncoder, DenseHead, TanhNormal
from models.rssm import RSSM, State

__all__ = ["DeterministicCell", "GRUCell", "make_cell", "ActionHead", "ConvDecoder",
           "ConvEncoder", "DenseHead", "TanhNormal", "RSSM", "State"]
