"""The CoPAD network, one module per idea (see MODEL.md)."""
from .copad import CoPAD, count_parameters, parameter_breakdown

__all__ = ['CoPAD', 'count_parameters', 'parameter_breakdown']
