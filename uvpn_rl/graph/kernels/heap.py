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


# lazy min-heap on (key, tie): a node may be queued more than once; each entry carries the sequence number ``hs``
# of its push, and the caller keeps the number of a node's live entry, so an entry whose number is not the node's
# is stale and skipped when popped. Sifts move no position array (cheaper than decrease-key in the searches).
@njit(cache=True, nogil=True, inline="always")
def _lput(hk, hc, hn, hs, i, key, tie, v, seq):
    hk[i] = key
    hc[i] = tie
    hn[i] = v
    hs[i] = seq


@njit(cache=True, nogil=True)
def _lpush(hk, hc, hn, hs, size, key, tie, v, seq):
    """Queue ``v`` with ``(key, tie)`` and sequence number ``seq``. Returns the new size (``<= hk.shape[0]``)."""
    i = size
    while i > 0:
        par = (i - 1) >> 1
        if key < hk[par] or (key == hk[par] and tie < hc[par]):
            _lput(hk, hc, hn, hs, i, hk[par], hc[par], hn[par], hs[par])
            i = par
        else:
            break
    _lput(hk, hc, hn, hs, i, key, tie, v, seq)
    return size + 1


@njit(cache=True, nogil=True)
def _lsift_down(hk, hc, hn, hs, i, size):
    key, tie, v, seq = hk[i], hc[i], hn[i], hs[i]
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and (hk[c + 1] < hk[c] or (hk[c + 1] == hk[c] and hc[c + 1] < hc[c])):
            c += 1
        if hk[c] < key or (hk[c] == key and hc[c] < tie):
            _lput(hk, hc, hn, hs, i, hk[c], hc[c], hn[c], hs[c])
            i = c
        else:
            break
    _lput(hk, hc, hn, hs, i, key, tie, v, seq)


@njit(cache=True, nogil=True)
def _lpop(hk, hc, hn, hs, size):
    """Remove the root (read its entry before calling). Returns the new size."""
    size -= 1
    if size > 0:
        _lput(hk, hc, hn, hs, 0, hk[size], hc[size], hn[size], hs[size])
        _lsift_down(hk, hc, hn, hs, 0, size)
    return size


@njit(cache=True, nogil=True)
def _lcompact(hk, hc, hn, hs, size, live_seq):
    """Drop the stale entries (``hs[i] != live_seq[hn[i]]``) and re-heapify; returns the new size."""
    n = 0
    for i in range(size):
        if hs[i] == live_seq[hn[i]]:
            _lput(hk, hc, hn, hs, n, hk[i], hc[i], hn[i], hs[i])
            n += 1
    for i in range(n // 2 - 1, -1, -1):
        _lsift_down(hk, hc, hn, hs, i, n)
    return n
