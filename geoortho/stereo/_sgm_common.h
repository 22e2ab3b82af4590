/* geoortho.stereo: what the dense matcher's two C modules (_sgm.c, _sgm_costs.c) share: buffers through the buffer
 * protocol (C-contiguous, sizes checked), the target attributes. */
#ifndef GEOORTHO_SGM_COMMON_H
#define GEOORTHO_SGM_COMMON_H
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
#define HOT __attribute__((target_clones("avx2", "default"))) /* avx2 implies popcnt */
#else
#define HOT
#endif
#if defined(__x86_64__) && defined(__GNUC__)
#define SGM_X86 1
#include <immintrin.h>
#else
#define SGM_X86 0
#endif

#define BIG 0x3FFF /* a path cost no real one reaches (sgm_native.py bounds the penalties) */

static inline int get_buffer(PyObject *obj, Py_buffer *b, Py_ssize_t nbytes, int writable, const char *name)
{
    if (PyObject_GetBuffer(obj, b, (writable ? PyBUF_WRITABLE : 0) | PyBUF_C_CONTIGUOUS) < 0)
        return -1;
    if (b->len != nbytes) {
        PyErr_Format(PyExc_ValueError, "%s: %zd bytes, expected %zd", name, b->len, nbytes);
        PyBuffer_Release(b);
        return -1;
    }
    return 0;
}

static inline int get_buffers(PyObject **objs, Py_buffer *bufs, const Py_ssize_t *sizes, const int *writable,
                       const char **names, int n)
{
    for (int k = 0; k < n; k++)
        if (get_buffer(objs[k], &bufs[k], sizes[k], writable[k], names[k]) < 0) {
            while (k-- > 0)
                PyBuffer_Release(&bufs[k]);
            return -1;
        }
    return 0;
}

static inline void release(Py_buffer *bufs, int n)
{
    for (int k = 0; k < n; k++)
        PyBuffer_Release(&bufs[k]);
}

#endif
