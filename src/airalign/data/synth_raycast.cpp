#include "airalign/data/synth_raycast.h"

#include <algorithm>
#include <cmath>

namespace airalign::data::synth_detail {

// ---- acceleration grid --------------------------------------------------------------------------------------------

namespace {

Aabb ref_box(const Scene& s, int ref) {
  if (ref >= 0) return s.convexes[static_cast<size_t>(ref)].box;
  const Sphere& sp = s.spheres[static_cast<size_t>(-ref - 1)];
  return {{sp.c.x - sp.r, sp.c.y - sp.r, sp.c.z - sp.r}, {sp.c.x + sp.r, sp.c.y + sp.r, sp.c.z + sp.r}};
}

}  // namespace

void build_accel(Scene& s) {
  auto& g = s.grid;
  g = Scene::Grid();
  std::vector<int> refs;
  for (size_t i = 0; i < s.convexes.size(); ++i) refs.push_back(static_cast<int>(i));
  for (size_t i = 0; i < s.spheres.size(); ++i) refs.push_back(-static_cast<int>(i) - 1);
  if (refs.empty()) return;
  Aabb all;
  std::vector<Aabb> boxes;
  for (int r : refs) {
    boxes.push_back(ref_box(s, r));
    const Aabb& b = boxes.back();
    all.lo = {std::min(all.lo.x, b.lo.x), std::min(all.lo.y, b.lo.y), std::min(all.lo.z, b.lo.z)};
    all.hi = {std::max(all.hi.x, b.hi.x), std::max(all.hi.y, b.hi.y), std::max(all.hi.z, b.hi.z)};
  }
  const double ext = std::max(all.hi.x - all.lo.x, all.hi.y - all.lo.y);
  g.cell = std::max(6.0, ext / 256.0);  // ~ a tree crown across, at most 256 x 256 cells
  g.x0 = all.lo.x - 1e-6, g.y0 = all.lo.y - 1e-6;
  g.zmin = all.lo.z, g.zmax = all.hi.z;
  g.nx = std::max(1, static_cast<int>(std::ceil((all.hi.x - g.x0) / g.cell + 1e-9)));
  g.ny = std::max(1, static_cast<int>(std::ceil((all.hi.y - g.y0) / g.cell + 1e-9)));
  const size_t cells = static_cast<size_t>(g.nx) * static_cast<size_t>(g.ny);
  std::vector<std::vector<int>> lists(cells);
  g.top.assign(cells, -1e300);
  auto cell_of = [&](double v, double origin, int n) {
    return std::clamp(static_cast<int>(std::floor((v - origin) / g.cell)), 0, n - 1);
  };
  for (size_t k = 0; k < refs.size(); ++k) {
    const Aabb& b = boxes[k];
    for (int iy = cell_of(b.lo.y, g.y0, g.ny); iy <= cell_of(b.hi.y, g.y0, g.ny); ++iy)
      for (int ix = cell_of(b.lo.x, g.x0, g.nx); ix <= cell_of(b.hi.x, g.x0, g.nx); ++ix) {
        size_t c = static_cast<size_t>(iy) * static_cast<size_t>(g.nx) + static_cast<size_t>(ix);
        lists[c].push_back(refs[k]);
        g.top[c] = std::max(g.top[c], b.hi.z);
      }
  }
  g.start.assign(cells + 1, 0);
  for (size_t c = 0; c < cells; ++c) {
    g.start[c + 1] = g.start[c] + static_cast<int>(lists[c].size());
    g.items.insert(g.items.end(), lists[c].begin(), lists[c].end());
  }
}

// ---- ray casting -------------------------------------------------------------------------------------------------

namespace {

// Ray against the intersection of half-spaces n.x <= d: the entry point is the last plane entered.
bool hit_convex(const Convex& c, const Ray& r, double tmax, double& t, int& face) {
  if (c.is_box) {
    // Slab test; the entry face is the near slab of the axis entered last (faces +x, -x, +y, -y, +z, -z).
    double tn = -kInf, tf = tmax;
    int fn = -1;
    auto slab = [&](double o, double inv, double lo, double hi, int face_pos) {
      double ta = (lo - o) * inv, tb = (hi - o) * inv;
      int f = face_pos + 1;  // entering through the low side (-axis face) when the ray goes up the axis
      if (ta > tb) std::swap(ta, tb), f = face_pos;
      if (ta > tn) tn = ta, fn = f;
      tf = std::min(tf, tb);
    };
    slab(r.o.x, r.inv.x, c.box.lo.x, c.box.hi.x, 0);
    slab(r.o.y, r.inv.y, c.box.lo.y, c.box.hi.y, 2);
    slab(r.o.z, r.inv.z, c.box.lo.z, c.box.hi.z, 4);
    if (tn > tf || tn <= kEps) return false;
    t = tn;
    face = fn;
    return true;
  }
  double tn = -kInf, tf = tmax;
  int fn = -1;
  for (int i = 0; i < c.faces; ++i) {
    double denom = dot(c.n[i], r.d);
    double dist = c.d[i] - dot(c.n[i], r.o);
    if (std::abs(denom) < 1e-15) {
      if (dist < 0) return false;
      continue;
    }
    double ti = dist / denom;
    if (denom < 0) {
      if (ti > tn) tn = ti, fn = i;
    } else if (ti < tf) {
      tf = ti;
    }
    if (tn > tf) return false;
  }
  if (fn < 0 || tn <= kEps) return false;
  t = tn;
  face = fn;
  return true;
}

bool hit_sphere(const Sphere& sp, const Ray& r, double tmax, double& t) {
  Vec3 oc = r.o - sp.c;
  double bq = dot(oc, r.d), cq = dot(oc, oc) - sp.r * sp.r;
  double disc = bq * bq - cq;
  if (disc < 0) return false;
  double sq = std::sqrt(disc);
  double t0 = -bq - sq;
  if (t0 <= kEps) t0 = -bq + sq;
  if (t0 <= kEps || t0 >= tmax) return false;
  t = t0;
  return true;
}

bool hit_ref(const Scene& s, int rf, const Ray& r, double tmax, double& t, int& f) {
  return rf >= 0 ? hit_convex(s.convexes[static_cast<size_t>(rf)], r, tmax, t, f)
                 : hit_sphere(s.spheres[static_cast<size_t>(-rf - 1)], r, tmax, t);
}

}  // namespace

// A closest hit inside the current cell ends the walk: anything nearer would lie in a cell already visited.
bool traverse(const Scene& s, const Ray& r, double& tbest, int& ref, int& face, bool any_hit) {
  const auto& g = s.grid;
  if (g.items.empty()) return false;
  const Aabb box{{g.x0, g.y0, g.zmin}, {g.x0 + g.nx * g.cell, g.y0 + g.ny * g.cell, g.zmax}};
  double t0 = kEps, t1 = tbest;
  for (int a = 0; a < 3; ++a) {
    const double o = a == 0 ? r.o.x : a == 1 ? r.o.y : r.o.z, inv = a == 0 ? r.inv.x : a == 1 ? r.inv.y : r.inv.z;
    const double lo = a == 0   ? box.lo.x
                      : a == 1 ? box.lo.y
                               : box.lo.z,
                 hi = a == 0   ? box.hi.x
                      : a == 1 ? box.hi.y
                               : box.hi.z;
    double ta = (lo - o) * inv, tb = (hi - o) * inv;
    t0 = std::max(t0, std::min(ta, tb)), t1 = std::min(t1, std::max(ta, tb));
  }
  if (t0 > t1) return false;
  const double px = r.o.x + r.d.x * t0, py = r.o.y + r.d.y * t0;
  int ix = std::clamp(static_cast<int>(std::floor((px - g.x0) / g.cell)), 0, g.nx - 1);
  int iy = std::clamp(static_cast<int>(std::floor((py - g.y0) / g.cell)), 0, g.ny - 1);
  const int sx = r.d.x > 0 ? 1 : -1, sy = r.d.y > 0 ? 1 : -1;
  double tnx = r.d.x > 0   ? (g.x0 + (ix + 1) * g.cell - r.o.x) * r.inv.x
               : r.d.x < 0 ? (g.x0 + ix * g.cell - r.o.x) * r.inv.x
                           : kInf;
  double tny = r.d.y > 0   ? (g.y0 + (iy + 1) * g.cell - r.o.y) * r.inv.y
               : r.d.y < 0 ? (g.y0 + iy * g.cell - r.o.y) * r.inv.y
                           : kInf;
  const double dtx = r.d.x != 0 ? g.cell * std::abs(r.inv.x) : kInf,
               dty = r.d.y != 0 ? g.cell * std::abs(r.inv.y) : kInf;
  double tc0 = t0;
  bool found = false;
  for (;;) {
    const double tc1 = std::min({tnx, tny, t1});
    const size_t c = static_cast<size_t>(iy) * static_cast<size_t>(g.nx) + static_cast<size_t>(ix);
    if (g.start[c] != g.start[c + 1] && std::min(r.o.z + r.d.z * tc0, r.o.z + r.d.z * tc1) <= g.top[c]) {
      for (int i = g.start[c]; i < g.start[c + 1]; ++i) {
        const int rf = g.items[static_cast<size_t>(i)];
        double t;
        int f = -1;
        if (hit_ref(s, rf, r, tbest, t, f) && t < tbest) {
          tbest = t;
          ref = rf >= 0 ? rf : rf - 1;  // spheres: -(index + 2), see Hit
          face = f;
          found = true;
          if (any_hit) return true;
        }
      }
    }
    if (tbest <= tc1 || tc1 >= t1) break;
    if (tnx <= tny) {
      ix += sx;
      if (ix < 0 || ix >= g.nx) break;
      tc0 = tnx;
      tnx += dtx;
    } else {
      iy += sy;
      if (iy < 0 || iy >= g.ny) break;
      tc0 = tny;
      tny += dty;
    }
  }
  return found;
}

Hit trace(const Scene& s, const Vec3& origin, const Vec3& dir) {
  Ray r = make_ray(origin, dir);
  Hit h;
  double tbest = kInf;
  if (dir.z < -1e-12) {
    double t = -origin.z / dir.z;
    if (t > kEps) {
      tbest = t;
      h.hit = true;
      h.ref = -1;
    }
  }
  int ref = 0, face = -1;
  if (traverse(s, r, tbest, ref, face, false)) {
    h.hit = true;
    h.ref = ref;
    h.face = face;
  }
  if (!h.hit) return h;
  h.t = tbest;
  h.p = origin + dir * tbest;
  if (h.ref == -1) {
    h.n = {0, 0, 1};
  } else if (h.ref >= 0) {
    h.n = s.convexes[static_cast<size_t>(h.ref)].n[h.face];
  } else {
    const Sphere& sp = s.spheres[static_cast<size_t>(-h.ref - 2)];
    h.n = normalize(h.p - sp.c);
  }
  return h;
}

void camera_ray(const SynthCamera& cam, double u, double v, Vec3& origin, Vec3& dir) {
  const auto& K = cam.K;
  const auto& M = cam.cam_to_world;
  double xc = (u - K[2]) / K[0], yc = (v - K[5]) / K[4];
  // World direction = R (xc, yc, 1), R = the 3x3 block of cam_to_world.
  dir = normalize({M[0] * xc + M[1] * yc + M[2], M[4] * xc + M[5] * yc + M[6], M[8] * xc + M[9] * yc + M[10]});
  origin = {M[3], M[7], M[11]};
}

}  // namespace airalign::data::synth_detail
