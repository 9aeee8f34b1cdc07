"""Indexed binary min-heap on ``(key, tie)`` used by the search kernels."""

from __future__ import annotations

from numba import njit


# min-heap on (key, tie) with a position array, so that a node is in the heap at most once (decrease-key)
@njit(cache=True, nogil=True, inline="always")
def _less(hk, hc, i, j):
    return hk[i] < hk[j] or (hk[i] == hk[j] and hc[i] < hc[j])


@njit(cache=True, nogil=True, inline="always")
def _swap(hk, hc, hn, pos, i, j):
    hk[i], hk[j] = hk[j], hk[i]
    hc[i], hc[j] = hc[j], hc[i]
    hn[i], hn[j] = hn[j], hn[i]
    pos[hn[i]] = i
    pos[hn[j]] = j


@njit(cache=True, nogil=True)
def _sift_up(hk, hc, hn, pos, i):
    while i > 0:
        par = (i - 1) >> 1
        if _less(hk, hc, i, par):
            _swap(hk, hc, hn, pos, i, par)
            i = par
        else:
            break


@njit(cache=True, nogil=True)
def _sift_down(hk, hc, hn, pos, i, size):
    while True:
        lft = 2 * i + 1
        if lft >= size:
            break
        c = lft
        if lft + 1 < size and _less(hk, hc, lft + 1, lft):
            c = lft + 1
        if _less(hk, hc, c, i):
            _swap(hk, hc, hn, pos, i, c)
            i = c
        else:
            break


@njit(cache=True, nogil=True)
def _push(hk, hc, hn, pos, size, key, tie, v):
    """Insert v, or lower its key if already queued. Returns the new size."""
    i = pos[v]
    if i >= 0:
        hk[i] = key
        hc[i] = tie
        _sift_up(hk, hc, hn, pos, i)
        _sift_down(hk, hc, hn, pos, pos[v], size)
        return size
    hk[size] = key
    hc[size] = tie
    hn[size] = v
    pos[v] = size
    _sift_up(hk, hc, hn, pos, size)
    return size + 1


@njit(cache=True, nogil=True)
def _pop(hk, hc, hn, pos, size):
    """Remove the root (read hn[0] before calling). Returns the new size."""
    pos[hn[0]] = -1
    size -= 1
    if size > 0:
        hk[0] = hk[size]
        hc[0] = hc[size]
        hn[0] = hn[size]
        pos[hn[0]] = 0
        _sift_down(hk, hc, hn, pos, 0, size)
    return size
