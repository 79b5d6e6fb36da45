"""The search's eight posture terms in one Warp kernel each way (forward, backward).

Why: the terms (:mod:`flexgrasp.search.losses`, :func:`flexgrasp.posture.centre_of_mass`,
:func:`flexgrasp.posture.gravity_torques`) read a few joints, the segments' centres and the
points that may touch the floor of each body: a few dozen numbers, in ~400 torch operations
a step and ~100 autograd nodes, 11-14 % of a search step of 32 or 64 candidates on the CPU
(bench/step_profile.py), almost all of it the operations' fixed cost. Here one thread per
body computes all eight, and its backward all their gradients, in double precision. The
torch functions stay the reference and the path for CUDA tensors or where Warp is missing;
tests/test_posture_kernel.py checks that both agree in values and gradients.

The arithmetic follows the reference term by term, gradients included where torch's rules
choose among several (a ReLU passes none at exactly 0; a maximum or minimum shares it evenly
among ties; a vector of zero length has no direction). Only the rounding differs (double
here, float32 there): the terms agree to ~1e-7 relative; over a search's hundreds of steps
that is enough for other humans, as any change of rounding gives (the fast preset's
validation with this kernel: README "Benchmarks", session 35).

Inputs are vertex-major where the rows come from the body's vertices ((n, B, 3): the
segment centres, the floor points, the heels), joints body-major (B, J, 3).
"""

import functools

import torch

from flexgrasp.geometry.warp_kernels import _launch_rows, _warp
from flexgrasp.geometry.warp_launch import array

#: the terms' order in the kernel's (B, 8) output
TERMS = (
    "free_arm",
    "free_arm_out",
    "free_arm_hang",
    "crouch",
    "stance",
    "balance",
    "flat_feet",
    "effort",
)

#: the terms' scalars, in this order, at the end of the packed floats (PostureConstants)
_PARAMS = (
    "drop_m",
    "sin_max_out",
    "max_hang_rad",
    "free_knee_rad",
    "max_stance_m",
    "band_m",
    "margin_m",
    "lift_m",
    "gravity",
)

# One body's terms (and, with ``want_grad``, their gradients scaled by ``grad_terms``), body
# ``i`` of B. Arrays are contiguous: centres (S, B), floor (P, B), heels (H, B) of vec3;
# joints (B, J) of vec3; consts_f the segment masses (S), the effort weights (E, S), the
# balance directions (D, 2) and _PARAMS; consts_i the free arm's joints (shoulder, elbow,
# wrist), the hips (left, right), the legs' (hips, knees, ankles; left, right), the E effort
# joints and the two feet segments. ``grads`` holds every gradient, zeroed by the caller,
# each laid out as its input; a thread writes only its own body's entries.
_POSTURE_SNIPPET = r"""
    struct D3 { double x, y, z; };
    const int B = centres.shape[1];
    const int S = centres.shape[0];
    const int J = joints.shape[1];
    const int P = floor_pts.shape[0];
    const int D = n_directions, E = n_effort;
    const int HL = heel_l.shape[0], HR = heel_r.shape[0];
    const int* jid = consts_i.data;
    const int* seg_ids = consts_i.data + 11 + E;
    const float* segment_mass = consts_f.data;
    const float* effort_w = segment_mass + S;
    const float* u = effort_w + (size_t)E * S;
    const float* prm = u + 2 * D;
    const double drop_m = prm[0], sin_max_out = prm[1], max_hang = prm[2];
    const double free_knee = prm[3], max_stance = prm[4];
    const float band = prm[5];
    const double margin = prm[6], lift = prm[7], gravity = prm[8];
    const wp::vec3* cen = centres.data;
    const wp::vec3* jts = joints.data + (size_t)i * J;
    const wp::vec3* flo = floor_pts.data;
    auto load = [](const wp::vec3& v) { D3 d = {v[0], v[1], v[2]}; return d; };
    auto centre = [&](int s) { return load(cen[(size_t)s * B + i]); };
    auto joint = [&](int j) { return load(jts[j]); };
    auto sub = [](D3 a, D3 b) { D3 d = {a.x - b.x, a.y - b.y, a.z - b.z}; return d; };
    auto dot = [](D3 a, D3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; };
    auto cross = [](D3 a, D3 b) {
        D3 d = {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
        return d;
    };
    auto scale = [](D3 a, double s) { D3 d = {a.x * s, a.y * s, a.z * s}; return d; };
    auto norm = [&](D3 a) { return sqrt(dot(a, a)); };
    const float* g = want_grad ? grad_terms.data + (size_t)i * 8 : nullptr;
    // the gradients, one buffer: centres (S, B), joints (B, J), floor (P, B), heels (H, B)
    wp::vec3* g_centres = grads.data;
    wp::vec3* g_joints = g_centres + (size_t)S * B;
    wp::vec3* g_floor = g_joints + (size_t)B * J;
    wp::vec3* g_heel_l = g_floor + (size_t)P * B;
    wp::vec3* g_heel_r = g_heel_l + (size_t)HL * B;
    wp::vec3* gjt = want_grad ? g_joints + (size_t)i * J : nullptr;
    auto add_joint = [&](int j, D3 v) {
        gjt[j][0] += (float)v.x; gjt[j][1] += (float)v.y; gjt[j][2] += (float)v.z;
    };
    auto add_centre = [&](int s, D3 v) {
        wp::vec3& o = g_centres[(size_t)s * B + i];
        o[0] += (float)v.x; o[1] += (float)v.y; o[2] += (float)v.z;
    };
    const double eps = 1e-12;  // F.normalize's
    float* out = terms.data + (size_t)i * 8;

    // centre of mass
    double total_mass = 0.0;
    D3 com = {0.0, 0.0, 0.0};
    for (int s = 0; s < S; ++s) {
        const double m = segment_mass[s];
        const D3 c = centre(s);
        com.x += m * c.x; com.y += m * c.y; com.z += m * c.z;
        total_mass += m;
    }
    com = scale(com, 1.0 / total_mass);
    D3 g_com = {0.0, 0.0, 0.0};

    const D3 shoulder = joint(jid[0]), elbow = joint(jid[1]), wrist = joint(jid[2]);

    // free_arm: relu(wrist.z - (shoulder.z - drop))
    {
        const double x = wrist.z - (shoulder.z - drop_m);
        out[0] = (float)(x > 0.0 ? x : 0.0);
        if (want_grad && x > 0.0) {
            D3 up = {0.0, 0.0, (double)g[0]};
            add_joint(jid[2], up);
            add_joint(jid[0], scale(up, -1.0));
        }
    }
    // free_arm_out: relu(normalize(elbow - shoulder) . normalize(lateral) - sin(max))
    {
        const D3 hl = joint(jid[3]), hr = joint(jid[4]);
        const D3 lat_raw = {hl.x - hr.x, hl.y - hr.y, 0.0};
        const double nl = norm(lat_raw), nlc = nl > eps ? nl : eps;
        const D3 lat = scale(lat_raw, 1.0 / nlc);
        const D3 arm_raw = sub(elbow, shoulder);
        const double na = norm(arm_raw), nac = na > eps ? na : eps;
        const D3 arm = scale(arm_raw, 1.0 / nac);
        const double c = dot(arm, lat);
        const double x = c - sin_max_out;
        out[1] = (float)(x > 0.0 ? x : 0.0);
        if (want_grad && x > 0.0) {
            const double w = g[1];
            // d (v / max(|v|, eps)) = (dv - v (v . dv) / |v|^2) / |v| above eps, dv / eps below
            D3 ga = na > eps ? scale(sub(lat, scale(arm, c)), w / na) : scale(lat, w / eps);
            D3 gl = nl > eps ? scale(sub(arm, scale(lat, c)), w / nl) : scale(arm, w / eps);
            gl.z = 0.0;  // the lateral axis is horizontal
            add_joint(jid[1], ga);
            add_joint(jid[0], scale(ga, -1.0));
            add_joint(jid[3], gl);
            add_joint(jid[4], scale(gl, -1.0));
        }
    }
    // free_arm_hang: relu(atan2(|arm.xy|, -arm.z) - max)
    {
        const D3 a = sub(wrist, shoulder);
        const double r = sqrt(a.x * a.x + a.y * a.y);
        const double x = atan2(r, -a.z) - max_hang;
        out[2] = (float)(x > 0.0 ? x : 0.0);
        if (want_grad && x > 0.0) {
            const double den = r * r + a.z * a.z;
            const double w = g[2];
            const double dr = den > 0.0 ? -a.z / den : 0.0;
            const double dz = den > 0.0 ? r / den : 0.0;
            D3 ga = {r > 0.0 ? w * dr * a.x / r : 0.0, r > 0.0 ? w * dr * a.y / r : 0.0, w * dz};
            add_joint(jid[2], ga);
            add_joint(jid[0], scale(ga, -1.0));
        }
    }
    // crouch: both knees' flexion beyond the free angle, summed
    {
        double sum = 0.0;
        for (int leg = 0; leg < 2; ++leg) {
            const int ih = jid[5 + leg], ik = jid[7 + leg], ia = jid[9 + leg];
            const D3 hip = joint(ih), knee = joint(ik), ankle = joint(ia);
            const D3 t = sub(knee, hip), k = sub(ankle, knee);
            const D3 c = cross(t, k);
            const double s = norm(c), d = dot(t, k);
            const double x = atan2(s, d) - free_knee;
            if (x > 0.0) {
                sum += x;
                if (want_grad) {
                    const double den = s * s + d * d;
                    const double ds = den > 0.0 ? d / den : 0.0;
                    const double dd = den > 0.0 ? -s / den : 0.0;
                    const D3 ch = s > 0.0 ? scale(c, 1.0 / s) : D3{0.0, 0.0, 0.0};
                    const double w = g[3];
                    const D3 kc = cross(k, ch), ct = cross(ch, t);
                    const D3 gt = {w * (ds * kc.x + dd * k.x), w * (ds * kc.y + dd * k.y),
                                   w * (ds * kc.z + dd * k.z)};
                    const D3 gk = {w * (ds * ct.x + dd * t.x), w * (ds * ct.y + dd * t.y),
                                   w * (ds * ct.z + dd * t.z)};
                    add_joint(ih, scale(gt, -1.0));
                    add_joint(ik, sub(gt, gk));
                    add_joint(ia, gk);
                }
            }
        }
        out[3] = (float)sum;
    }
    // stance: relu(|feet apart on the floor plane| - max)
    {
        const int fl = seg_ids[0], fr = seg_ids[1];
        const D3 a = centre(fl), b = centre(fr);
        const double dx = a.x - b.x, dy = a.y - b.y;
        const double n = sqrt(dx * dx + dy * dy);
        const double x = n - max_stance;
        out[4] = (float)(x > 0.0 ? x : 0.0);
        if (want_grad && x > 0.0 && n > 0.0) {
            const D3 gd = {g[4] * dx / n, g[4] * dy / n, 0.0};
            add_centre(fl, gd);
            add_centre(fr, scale(gd, -1.0));
        }
    }
    // balance: the centre of mass beyond the support polygon's edges (losses.balance_loss)
    {
        const int max_d = 64, max_touching = 512;
        int extreme[max_d];
        // the contacts, in their order (a few dozen for a standing body), copied together;
        // with more than max_touching, every point is scanned for each direction
        int touching[max_touching];
        float tx[max_touching], ty[max_touching];
        int count = 0;
        bool scan_all = false;
        for (int p = 0; p < P; ++p) {
            const wp::vec3& q = flo[(size_t)p * B + i];
            if (!(q[2] <= band)) continue;
            if (count < max_touching) {
                touching[count] = p;
                tx[count] = q[0];
                ty[count] = q[1];
                ++count;
            } else {
                scan_all = true;
            }
        }
        const bool any = count > 0;
        for (int d = 0; d < D && any; ++d) {
            const float ux = u[2 * d], uy = u[2 * d + 1];
            // the first contact furthest out wins a tie, as torch's argmax
            int at = -1;
            if (!scan_all) {
                float best = ux * tx[0] + uy * ty[0];
                at = 0;
                for (int k = 1; k < count; ++k) {
                    const float r = ux * tx[k] + uy * ty[k];
                    if (r > best) { best = r; at = k; }
                }
                at = touching[at];
            } else {
                float best = 0.0f;
                for (int p = 0; p < P; ++p) {
                    const wp::vec3& q = flo[(size_t)p * B + i];
                    if (!(q[2] <= band)) continue;
                    const float r = ux * q[0] + uy * q[1];
                    if (at < 0 || r > best) { best = r; at = p; }
                }
            }
            extreme[d] = at;
        }
        if (!any) {
            out[5] = (float)(1.0 + margin);  // no contact: a large loss, no gradient
        } else {
            double beyond[max_d], nx[max_d], ny[max_d];
            double top = -1e300;
            for (int d = 0; d < D; ++d) {
                const wp::vec3& c0 = flo[(size_t)extreme[d] * B + i];
                const wp::vec3& c1 = flo[(size_t)extreme[(d + 1) % D] * B + i];
                const float ex = c1[0] - c0[0], ey = c1[1] - c0[1];
                const float len = sqrtf(ex * ex + ey * ey);
                if (len > 1e-6f) { nx[d] = ey / len; ny[d] = -ex / len; }
                else { nx[d] = u[2 * d]; ny[d] = u[2 * d + 1]; }
                beyond[d] = (com.x - c0[0]) * nx[d] + (com.y - c0[1]) * ny[d];
                if (beyond[d] > top) top = beyond[d];
            }
            const double x = top + margin;
            out[5] = (float)(x > 0.0 ? x : 0.0);
            if (want_grad && x > 0.0) {
                int ties = 0;
                for (int d = 0; d < D; ++d) ties += beyond[d] == top;
                const double w = g[5] / ties;
                for (int d = 0; d < D; ++d) {
                    if (beyond[d] != top) continue;
                    g_com.x += w * nx[d];
                    g_com.y += w * ny[d];
                    wp::vec3& o = g_floor[(size_t)extreme[d] * B + i];
                    o[0] -= (float)(w * nx[d]);
                    o[1] -= (float)(w * ny[d]);
                }
            }
        }
    }
    // flat_feet: relu(the lower heel's height - lift), where only feet touch the floor
    {
        out[6] = 0.0f;
        if (feet_only.data[i] && HL > 0 && HR > 0) {
            const int H[2] = {HL, HR};
            const wp::vec3* hv[2] = {heel_l.data, heel_r.data};
            double low[2];
            for (int h = 0; h < 2; ++h) {
                low[h] = 1e300;
                for (int k = 0; k < H[h]; ++k) {
                    const double z = hv[h][(size_t)k * B + i][2];
                    if (z < low[h]) low[h] = z;
                }
            }
            const double m = low[0] < low[1] ? low[0] : low[1];
            const double x = m - lift;
            out[6] = (float)(x > 0.0 ? x : 0.0);
            if (want_grad && x > 0.0) {
                wp::vec3* gh[2] = {g_heel_l, g_heel_r};
                const int heels = (low[0] == m) + (low[1] == m);
                for (int h = 0; h < 2; ++h) {
                    if (low[h] != m) continue;
                    int ties = 0;
                    for (int k = 0; k < H[h]; ++k) ties += (double)hv[h][(size_t)k * B + i][2] == m;
                    const double w = (double)g[6] / heels / ties;
                    for (int k = 0; k < H[h]; ++k)
                        if ((double)hv[h][(size_t)k * B + i][2] == m)
                            gh[h][(size_t)k * B + i][2] += (float)w;
                }
            }
        }
    }
    // effort: the effort joints' gravity torques, summed (posture.gravity_torques)
    {
        double sum = 0.0;
        for (int e = 0; e < E; ++e) {
            const float* we = effort_w + (size_t)e * S;
            double mass = 0.0;
            D3 c = {0.0, 0.0, 0.0};
            for (int s = 0; s < S; ++s) {
                const double m = we[s];
                if (m == 0.0) continue;
                const D3 p = centre(s);
                c.x += m * p.x; c.y += m * p.y; c.z += m * p.z;
                mass += m;
            }
            c = scale(c, 1.0 / mass);
            const int ij = jid[11 + e];
            const D3 v = sub(c, joint(ij));
            const double lever = sqrt(v.x * v.x + v.y * v.y);
            sum += mass * gravity * lever;
            if (want_grad && lever > 0.0) {
                const double w = g[7] * mass * gravity / lever;
                const D3 gv = {w * v.x, w * v.y, 0.0};
                add_joint(ij, scale(gv, -1.0));
                for (int s = 0; s < S; ++s) {
                    if (we[s] == 0.0f) continue;
                    add_centre(s, scale(gv, we[s] / mass));
                }
            }
        }
        out[7] = (float)sum;
    }
    // the centre of mass's gradient onto the segments' centres
    if (want_grad && (g_com.x != 0.0 || g_com.y != 0.0)) {
        for (int s = 0; s < S; ++s)
            add_centre(s, scale(g_com, segment_mass[s] / total_mass));
    }
"""


@functools.cache
def _posture_kernel():
    """The kernel, or None without Warp."""
    wp = _warp()
    if wp is None:
        return None

    @wp.func_native(_POSTURE_SNIPPET)
    def posture_of(
        centres: wp.array2d(dtype=wp.vec3),
        joints: wp.array2d(dtype=wp.vec3),
        floor_pts: wp.array2d(dtype=wp.vec3),
        heel_l: wp.array2d(dtype=wp.vec3),
        heel_r: wp.array2d(dtype=wp.vec3),
        feet_only: wp.array(dtype=wp.int32),
        consts_f: wp.array(dtype=wp.float32),
        consts_i: wp.array(dtype=wp.int32),
        n_effort: int,
        n_directions: int,
        grad_terms: wp.array2d(dtype=wp.float32),
        want_grad: int,
        i: int,
        terms: wp.array2d(dtype=wp.float32),
        grads: wp.array(dtype=wp.vec3),
    ):
        """The snippet is the body."""

    @wp.kernel
    def posture_terms(
        centres: wp.array2d(dtype=wp.vec3),
        joints: wp.array2d(dtype=wp.vec3),
        floor_pts: wp.array2d(dtype=wp.vec3),
        heel_l: wp.array2d(dtype=wp.vec3),
        heel_r: wp.array2d(dtype=wp.vec3),
        feet_only: wp.array(dtype=wp.int32),
        consts_f: wp.array(dtype=wp.float32),
        consts_i: wp.array(dtype=wp.int32),
        n_effort: int,
        n_directions: int,
        grad_terms: wp.array2d(dtype=wp.float32),
        want_grad: int,
        offset: int,
        terms: wp.array2d(dtype=wp.float32),
        grads: wp.array(dtype=wp.vec3),
    ):
        posture_of(
            centres,
            joints,
            floor_pts,
            heel_l,
            heel_r,
            feet_only,
            consts_f,
            consts_i,
            n_effort,
            n_directions,
            grad_terms,
            want_grad,
            wp.tid() + offset,
            terms,
            grads,
        )

    return wp, posture_terms


class PostureConstants:
    """What the kernel reads besides the bodies: the skeleton's indices, the segments'
    masses and the terms' scalars (one per problem, on the CPU), packed in one float32 and
    one int32 array: a Warp array's description costs about as much as the kernel's work
    on a body, so the constant ones are described once."""

    def __init__(
        self,
        segment_mass: torch.Tensor,
        effort_weights: torch.Tensor,
        arm_joints: list[int],
        hip_joints: list[int],
        leg_joints: torch.Tensor,
        effort_joints: torch.Tensor,
        feet_segments: tuple[int, int],
        directions: torch.Tensor,
        **params: float,
    ):
        if set(params) != set(_PARAMS):
            raise ValueError(f"posture kernel parameters {sorted(params)} != {sorted(_PARAMS)}")
        if len(directions) > 64:
            raise ValueError("the balance term takes at most 64 directions")
        if len(arm_joints) != 3 or len(hip_joints) != 2 or leg_joints.numel() != 6:
            raise ValueError("the posture kernel takes 3 arm joints, 2 hips and 3 x 2 leg joints")
        self.n_effort, self.n_directions = len(effort_joints), len(directions)
        self.segments = len(segment_mass)
        floats = [segment_mass.reshape(-1), effort_weights.reshape(-1), directions.reshape(-1)]
        floats.append(torch.tensor([params[k] for k in _PARAMS]))
        self.floats = torch.cat([f.detach().float().cpu() for f in floats]).contiguous()
        ids = [*arm_joints, *hip_joints, *leg_joints.reshape(-1).tolist()]
        ids += [*effort_joints.tolist(), *feet_segments]
        self.ints = torch.tensor(ids, dtype=torch.int32)
        # the forward pass's stand-ins for the gradients' arrays
        self._none = (torch.zeros(0, len(TERMS)), torch.zeros(0, 3))
        self._described = None

    def described(self, wp) -> list:
        """The constant arguments, described once: the packed arrays, their counts, and the
        forward pass's stand-ins for the gradients' arrays."""
        if self._described is None:
            self._described = [
                array(wp, self.floats),
                array(wp, self.ints),
                self.n_effort,
                self.n_directions,
                array(wp, self._none[0]),
                array(wp, self._none[1], wp.vec3),
            ]
        return self._described


def _launch(
    consts: PostureConstants,
    inputs: list[torch.Tensor],
    feet_only: torch.Tensor,
    grad_terms: torch.Tensor | None,
) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """(terms (B, 8), the inputs' gradients (each shaped as its input; with ``grad_terms``
    only, else empty))."""
    wp, kernel = _posture_kernel()
    batch = inputs[1].shape[0]
    if inputs[0].shape[0] != consts.segments:
        raise ValueError(
            f"{inputs[0].shape[0]} segment centres, the masses are for {consts.segments}"
        )
    terms = torch.empty(batch, len(TERMS))
    floats, ints, n_effort, n_directions, no_g, no_grads = consts.described(wp)
    head = [array(wp, t, wp.vec3) for t in inputs]
    head += [array(wp, feet_only), floats, ints, n_effort, n_directions]
    grads: list[torch.Tensor] = []
    if grad_terms is None:
        head += [no_g, 0]
        out = no_grads
    else:
        head += [array(wp, grad_terms.detach().float().contiguous()), 1]
        flat = torch.zeros(sum(t.numel() for t in inputs) // 3, 3)
        out = array(wp, flat, wp.vec3)
        start = 0
        for t in inputs:
            grads.append(flat[start : start + t.numel() // 3].view(t.shape))
            start += t.numel() // 3
    _launch_rows(wp, kernel, batch, head, [array(wp, terms), out], min_items=256)
    return terms, grads


class _PostureTerms(torch.autograd.Function):
    @staticmethod
    def forward(ctx, consts, feet_only, centres, joints, floor_pts, heel_l, heel_r):
        inputs = [
            t.detach().float().contiguous() for t in (centres, joints, floor_pts, heel_l, heel_r)
        ]
        terms, _ = _launch(consts, inputs, feet_only, None)
        ctx.consts = consts
        ctx.save_for_backward(feet_only, *inputs)
        return terms

    @staticmethod
    def backward(ctx, grad_terms):
        feet_only, *inputs = ctx.saved_tensors
        _, grads = _launch(ctx.consts, inputs, feet_only, grad_terms)
        return (None, None, *grads)


def posture_terms_fused(
    consts: PostureConstants,
    centres: torch.Tensor,
    joints: torch.Tensor,
    floor_pts: torch.Tensor,
    heels: list[torch.Tensor] | None,
    feet_only: torch.Tensor | None,
) -> torch.Tensor | None:
    """The eight posture terms (B, 8) in :data:`TERMS` order, differentiable w.r.t. the
    segment centres (S, B, 3), the joints (B, J, 3), the floor points (P, B, 3) and the heels
    (left, right: (H, B, 3) each; None: no flat-feet term); feet_only (B,) bool, where only
    feet touch the floor (None with no heels). None where the kernel does not apply (CUDA
    tensors, no Warp): the caller computes the torch reference instead."""
    if any(t.device.type != "cpu" for t in (centres, joints, floor_pts)):
        return None
    if _posture_kernel() is None:
        return None
    batch = joints.shape[0]
    if heels is None or feet_only is None:  # no flat-feet term: zero for every body
        heels = [torch.zeros(0, batch, 3), torch.zeros(0, batch, 3)]
        feet_only = torch.zeros(batch, dtype=torch.int32)
    feet_only = feet_only.detach().to(torch.int32).contiguous()
    return _PostureTerms.apply(consts, feet_only, centres, joints, floor_pts, *heels)


__all__ = ["TERMS", "PostureConstants", "posture_terms_fused"]
