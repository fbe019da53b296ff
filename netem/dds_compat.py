"""What the cyclonedds 0.10.2 binding lacks or does differently, made to look like 11.x for :mod:`netem.dds`.

The binding built from source against Debian's Cyclone 0.10.2 (the secure build and the
Raspberry Pi build, docs/deploy-pi.md) has no ``DataWriter.get_publication_matched_status``,
``DataReader.get_subscription_matched_status`` nor ``DataReader.get_liveliness_changed_status``
(they came with 11.x). They are thin calls of the C API's ``dds_get_publication_matched_status``
/ ``dds_get_subscription_matched_status`` / ``dds_get_liveliness_changed_status``, added here to
the classes when missing. Its raw
``_clayer.ddspy_take(reader, n)`` has no state mask (it takes every sample, which is the
mask :mod:`netem.dds` passes); it is wrapped to take (and ignore) the mask of 11.x's
``ddspy_take(reader, mask, n)``. Import this before ``cyclonedds._clayer`` is imported from
elsewhere. On 11.x this module changes nothing.
"""

from __future__ import annotations

import ctypes as ct

from cyclonedds import _clayer
from cyclonedds.core import DDSException
from cyclonedds.internal import dds_c_t, load_cyclonedds
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader


def _getter(cname: str, status: type):
    fn = getattr(load_cyclonedds(), cname)
    fn.restype = dds_c_t.returnv
    fn.argtypes = [dds_c_t.entity, ct.POINTER(status)]

    def get(self):
        st = status()
        ret = fn(self._ref, ct.byref(st))
        if ret < 0:
            raise DDSException(ret, f"{cname} of {type(self).__name__}")
        return st

    return get


#: the 0.10 API (no matched-status getters, a two-argument ddspy_take)
V010 = not hasattr(DataWriter, "get_publication_matched_status")

if V010:
    _take_any = _clayer.ddspy_take

    def _ddspy_take(ref, mask, n):
        return _take_any(ref, n)

    _clayer.ddspy_take = _ddspy_take
    DataWriter.get_publication_matched_status = _getter("dds_get_publication_matched_status",
                                                        dds_c_t.publication_matched_status)
    DataReader.get_subscription_matched_status = _getter("dds_get_subscription_matched_status",
                                                         dds_c_t.subscription_matched_status)
if not hasattr(DataReader, "get_liveliness_changed_status"):
    DataReader.get_liveliness_changed_status = _getter("dds_get_liveliness_changed_status",
                                                       dds_c_t.liveliness_changed_status)
