/* The algorithm of the compiled example: the convex hull of points in the plane by
 * Andrew's monotone chain (A. M. Andrew, "Another efficient algorithm for convex hulls in
 * two dimensions", Information Processing Letters 9(5), 1979), O(n log n).
 *
 * Protocol (what hull_service.py speaks): stdin holds N points as 2N little-endian
 * float64 values x0 y0 x1 y1 ...; stdout gets the hull's area, then its M vertices
 * counter-clockwise from the leftmost (then lowest) point, as 1 + 2M float64 values.
 * Collinear points on the hull's edges are left out. Exit status 2 on bad input. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct { double x, y; } point;

static int by_x_then_y(const void *a, const void *b) {
    const point *p = a, *q = b;
    if (p->x != q->x) return p->x < q->x ? -1 : 1;
    if (p->y != q->y) return p->y < q->y ? -1 : 1;
    return 0;
}

/* > 0 when o -> a -> b turns counter-clockwise. */
static double cross(point o, point a, point b) {
    return (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x);
}

static point *read_points(size_t *count) {
    size_t capacity = 1024, used = 0, got;
    double *values = malloc(capacity * sizeof(double));
    while (values && (got = fread(values + used, sizeof(double), capacity - used, stdin)) > 0) {
        used += got;
        if (used == capacity) {
            capacity *= 2;
            double *grown = realloc(values, capacity * sizeof(double));
            if (!grown) { free(values); return NULL; }
            values = grown;
        }
    }
    if (!values || used % 2 != 0) { free(values); return NULL; }
    *count = used / 2;
    return (point *)values;
}

int main(void) {
    size_t n = 0;
    point *pts = read_points(&n);
    if (!pts) { fprintf(stderr, "convex_hull: expected pairs of float64 on stdin\n"); return 2; }
    qsort(pts, n, sizeof(point), by_x_then_y);
    point *hull = malloc((2 * n + 1) * sizeof(point));
    size_t k = 0;
    for (size_t i = 0; i < n; i++) {                 /* lower hull */
        while (k >= 2 && cross(hull[k - 2], hull[k - 1], pts[i]) <= 0) k--;
        hull[k++] = pts[i];
    }
    for (size_t i = n - 1, lower = k + 1; n > 1 && i-- > 0;) {   /* upper hull */
        while (k >= lower && cross(hull[k - 2], hull[k - 1], pts[i]) <= 0) k--;
        hull[k++] = pts[i];
    }
    if (k > 1) k--;                                  /* the last point repeats the first */
    double area = 0;
    for (size_t i = 0; i < k; i++) {
        point a = hull[i], b = hull[(i + 1) % k];
        area += a.x * b.y - b.x * a.y;
    }
    area /= 2;
    fwrite(&area, sizeof(double), 1, stdout);
    fwrite(hull, sizeof(point), k, stdout);
    free(hull);
    free(pts);
    return ferror(stdout) ? 1 : 0;
}
