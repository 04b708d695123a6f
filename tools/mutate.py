"""Mutation audit: plant plausible bugs one at a time and check that the tests catch them.

    python tools/mutate.py                 # every mutant; prints a markdown table and the run time
    python tools/mutate.py --only NAME ... # some mutants
    python tools/mutate.py --list          # the list, without running anything

Each mutant is (name, file, original snippet, replacement, test selection). The snippet
must occur exactly once in the file (``tests/tools/test_mutate.py`` checks that on the
current tree, so the list cannot go stale silently); when the code has moved, the
mutant is reported "not applicable" and its snippet needs updating. Keep snippets short
(one line where possible) so they survive rewrites around them.

All mutants are applied to ONE copy of the repository at a fixed path (--workdir,
default /tmp/qjulia-mutants): the copy is synchronised with this tree (contents and
mtimes), so numba's on-disk cache of unchanged files stays valid from run to run. After
each mutant the file's contents and mtime are restored. numba's cache does not track
dependencies between files (grid_kernels inlines orbit_point from kernels), so for a
mutant under qjulia/fractal/ the cached kernels of that folder are moved aside while it
runs and put back afterwards.

A mutant is "caught" when its tests fail (or time out), "survived" when they pass. The
selections are run once on the unmutated copy first; a selection that fails there makes
the run stop (a failing baseline catches everything).
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Mutant:
    name: str
    file: str
    original: str
    replacement: str
    tests: tuple[str, ...]


T_TRACER = "tests/march/test_tracer.py"
T_TWINS = "tests/fractal/test_twins.py"
T_KERNELS = "tests/fractal/test_kernels.py"
T_PRED = "tests/meshing/test_predicate.py"
T_MESH = "tests/meshing/test_mesh.py"
T_BOUNDS = "tests/meshing/test_error_bounds.py"
T_IO = "tests/io/test_files.py"
T_CHECKS = "tests/meshing/test_checks.py"
T_STREAM = "tests/meshing/test_streaming.py"
T_GOLDEN = "tests/rendering/test_golden.py"
T_MAPS = "tests/rendering/test_value_maps.py"
T_HARD = "tests/test_hard_cases.py"
T_CLI = "tests/cli/test_cli.py"
T_VAL = "tests/validate/test_validate.py"
T_VORA = "tests/validate/test_validate_oracles.py"
T_ORACLES = "tests/march/test_tracer_oracles.py"
T_DUST = "tests/meshing/test_dust_pieces.py"
T_TX = "tests/io/test_transaction.py"
T_ROBUST = "tests/cli/test_robust.py"
T_PROGRESS = "tests/io/test_progress.py"
T_CONS = "tests/meshing/test_consumers.py"
T_GLB = "tests/meshing/test_glb.py"
T_SURVEY = "tests/meshing/test_thickness_survey.py"
T_PRINT = "tests/meshing/test_print.py"
T_PFLAGS = "tests/cli/test_print_flags.py"
T_SIMPLIFY = "tests/meshing/test_simplify.py"
T_HBOUND = "tests/meshing/test_bound.py"
T_CERTIFY = "tests/meshing/test_certify_opt_in.py"
T_CUT = "tests/validate/test_cut_plane.py"
T_NUMBERS = "tests/validate/test_report_numbers.py"
T_PNUM = "tests/meshing/test_print_numbers.py"
T_ACCEPT = "tests/meshing/test_acceptance.py"
T_STITCH = "tests/distributed/test_stitch_labels.py"
T_THICKB = "tests/distributed/test_thicken_bricks.py"
#: the bricked thickening compared with one process in bricks of 16 (its ball-only bricks included)
K_THICKB = (T_THICKB, "-k", "is_the_one_process and 16")
T_DUPS = "tests/io/test_duplicate_outputs.py"
T_SEEDS = "tests/meshing/test_seed_lines.py"
T_RMATRIX = "tests/march/test_render_matrix.py"
T_MMATRIX = "tests/meshing/test_mesh_matrix.py"
T_INT = "tests/cli/test_interrupt.py"
T_CPROG = "tests/cli/test_progress_cli.py"
T_SHADEK = "tests/rendering/test_shade_kernel.py"
T_SURF = "tests/validate/test_surface.py"
T_BUDGET = "tests/validate/test_budget.py"
T_REF = "tests/validate/test_reference.py"
T_DEEV = "tests/rendering/test_de_evals.py"

K = "qjulia/fractal/kernels.py"
GK = "qjulia/fractal/grid_kernels.py"
PK = "qjulia/fractal/packets.py"

MUTANTS = [
    # ---- kernels
    Mutant("kernel: NaN/inf DE is a miss", K,
           "        if not (de > eps0 + eps1 * t) or de == math.inf:",
           "        if de <= eps0 + eps1 * t:", (T_TRACER, "-k", "non_finite")),
    Mutant("kernel: critical-point DE left at inf", K,
           "        if not (de < math.inf):  # inf (dr2 == 0 at the critical point) or NaN\n            de = 0.0",
           "        if not (de < math.inf):  # inf (dr2 == 0 at the critical point) or NaN\n            de = de",
           (T_TRACER, "-k", "critical")),
    Mutant("kernel: derivative factor 2 instead of 4", K,
           "        dr2 = 4.0 * r2 * dr2", "        dr2 = 2.0 * r2 * dr2", (T_KERNELS,)),
    Mutant("kernel: DE without the 1/2", K,
           "        de = 0.5 * r * math.log(r) / math.sqrt(dr2)", "        de = r * math.log(r) / math.sqrt(dr2)",
           (T_KERNELS, "-k", "c0_oracle")),
    Mutant("kernel: one iteration too many", K,
           "    while n < maxit and r2 <= bail2:\n        dr2 = 4.0",
           "    while n <= maxit and r2 <= bail2:\n        dr2 = 4.0", (T_MAPS, "-k", "escape_counts")),
    Mutant("kernel: analytic normal Jacobian sign", K,
           "            J[k, 0] = 2.0 * (q0 * da - q1 * d1 - q2 * d2 - q3 * d3)",
           "            J[k, 0] = 2.0 * (q0 * da + q1 * d1 - q2 * d2 - q3 * d3)", (T_TWINS, "-k", "analytic")),
    Mutant("kernel: shadow ray passes NaN/inf", K,
           "            if not (de > eps) or de == math.inf:  # NaN and +inf occlude, never pass",
           "            if de <= eps:  # NaN and +inf occlude, never pass", (T_TRACER, "-k", "shadow")),
    Mutant("kernel: soft shadow keeps the max", K,
           "                if v < res:", "                if v > res:", (T_TWINS, "-k", "shadow and soft")),
    Mutant("kernel: ray start not clamped at the eye", "qjulia/fractal/ray_rules.py",
           "    if t0 < 0.0:\n        t0 = 0.0", "    if t0 < -1e300:\n        t0 = 0.0", (T_TRACER, "-k", "eye_inside")),
    Mutant("kernel: escape potential uses 2^-(n+1)", K,
           "    return 0.5 * math.log(r2) * 0.5 ** n", "    return 0.5 * math.log(r2) * 0.5 ** (n + 1)",
           (T_TWINS, "-k", "potential")),
    # ---- packet kernels (the production path; the scalar ones above are their reference)
    Mutant("packets: NaN/inf DE is a miss", PK,
           "        hit = (not (de > eps0 + eps1 * t)) | (de == math.inf)", "        hit = de <= eps0 + eps1 * t",
           (T_TRACER, "-k", "non_finite")),
    Mutant("packets: critical-point DE left at inf", PK,
           "    esc = (r2 > bail2) & (dr2 <= DR2_LIMIT) & (de < math.inf)", "    esc = (r2 > bail2) & (dr2 <= DR2_LIMIT)",
           (T_TRACER, "-k", "critical")),
    Mutant("packets: shadow ray passes NaN/inf", PK,
           "        occ = (not (de > eps)) | (de == math.inf)", "        occ = de <= eps", (T_TRACER, "-k", "shadow")),
    Mutant("packets: one iteration too many", PK,
           "                act = (n < maxit) & (r2 <= bail2) & (dr2 <= DR2_LIMIT)",
           "                act = (n <= maxit) & (r2 <= bail2) & (dr2 <= DR2_LIMIT)", (T_MAPS, "-k", "escape_counts")),
    Mutant("packets: log off by a term", PK,
           "    t1 = w * (_LG2 + w * (_LG4 + w * _LG6))", "    t1 = w * (_LG2 + w * _LG4)", (T_KERNELS, "-k", "c0_oracle")),
    Mutant("packets grid: non-finite DE is outside", PK,
           "    d = de if de < math.inf else 0.0", "    d = de if de < math.inf else 1e300",
           (T_ORACLES, "-k", "sparse_field")),
    Mutant("packets grid: outer layer not forced outside", PK,
           "                                if gi <= 0 or gj <= 0 or gk <= 0 or gi >= n or gj >= n or gk >= n:",
           "                                if gi < 0 or gj < 0 or gk < 0 or gi > n or gj > n or gk > n:",
           (T_HARD, "-k", "capped")),
    Mutant("packets grid: no nudge off the level", PK,
           "    if abs(v) < nudge:\n        v = -nudge if v < 0.0 else nudge\n    return np.float32(v)",
           "    if abs(v) < 0.0:\n        v = -nudge if v < 0.0 else nudge\n    return np.float32(v)",
           (T_MESH, "-k", "sparse_equals_dense")),
    # ---- grid kernels and sampler
    Mutant("grid: non-finite DE is outside", GK,
           "        d = 0.0\n    v = d - level", "        d = 1e300\n    v = d - level", (T_ORACLES, "-k", "grid")),
    Mutant("grid: outer layer not forced outside", GK,
           "    if i <= 0 or j <= 0 or k <= 0 or i >= n or j >= n or k >= n:",
           "    if i < 0 or j < 0 or k < 0 or i > n or j > n or k > n:", (T_HARD, "-k", "capped")),
    Mutant("grid: no nudge off the level", GK,
           "    if abs(v) < nudge:", "    if abs(v) < 0.0:", (T_HARD, "-k", "nudged")),
    Mutant("sampler: flood fill only along x", "qjulia/meshing/sampling.py",
           "                    go = _sign_change(face) & act", "                    go = _sign_change(face) & act & (axis == 0)",
           (T_MESH, "-k", "sparse_equals_dense")),
    Mutant("sampler: flood fill only towards +axis", "qjulia/meshing/sampling.py",
           "                for side in (0, 1):", "                for side in (1,):",
           (T_MESH, "-k", "sparse_equals_dense")),
    # ---- extraction and welding
    Mutant("extract: cubes between stacked blocks meshed", "qjulia/meshing/extract.py",
           "        mask[m::m] = False", "        mask[m::m] = mask[m::m]", ("tests/meshing/test_blocks.py",)),
    Mutant("weld: far block faces not welded", "qjulia/meshing/extract.py",
           "                b |= (x == 0.0) | (x == m - 1)",
           "                b |= (x == 0.0)", (T_MESH, "-k", "sparse_equals_dense")),
    Mutant("weld: half-voxel tolerance for on-edge coordinates", "qjulia/meshing/extract.py",
           "_EDGE_TOL = 1e-6", "_EDGE_TOL = 0.5", (T_MESH, "-k", "sparse_equals_dense or weld")),
    # ---- predicate, orientation, gate
    Mutant("predicate: directed-edge check skipped", "qjulia/meshing/repair.py",
           "                misoriented += 1     # a directed edge used more than once",
           "                misoriented += 0", (T_PRED,)),
    Mutant("predicate: boundary edges not counted", "qjulia/meshing/repair.py",
           "            boundary += 1", "            boundary += 0", (T_PRED,)),
    Mutant("predicate: non-manifold only above 4 faces", "qjulia/meshing/repair.py",
           "            elif cnt > 2:\n                nonmanifold += 1", "            elif cnt > 4:\n                nonmanifold += 1",
           (T_PRED,)),
    Mutant("predicate: any non-zero volume", "qjulia/meshing/repair.py",
           "                and self.volume > 0 and", "                and self.volume != 0 and", (T_PRED,)),
    Mutant("predicate: zero-area faces not degenerate", "qjulia/meshing/repair.py",
           "degenerate_faces=max(rep, int(zero))", "degenerate_faces=rep", (T_PRED,)),
    Mutant("pipeline: orientation flips outward meshes", "qjulia/meshing/stages/clean.py",
           "    if volume < 0:   # marching cubes winds outward", "    if volume > 0:   # marching cubes winds outward",
           (T_MESH, "-k", "ball_volume")),
    Mutant("gate: only non-finite vertices rejected", "qjulia/meshing/repair.py",
           "    if m is None:\n        raise MeshError(f\"manifold3d rejected the mesh: {st.name}\")",
           "    if m is None and st.name == \"NonFiniteVertex\":\n        raise MeshError(f\"manifold3d rejected the mesh: {st.name}\")",
           (T_PRED,)),
    Mutant("simplify: measured distances ten times too small", "qjulia/meshing/distance.py",
           "        out[q] = math.sqrt(best)", "        out[q] = 0.1 * math.sqrt(best)",
           (T_SIMPLIFY, "-k", "brute_force or agree_with_pymeshlab")),
    Mutant("simplify: the bounds over the threshold not made exact", "qjulia/meshing/distance.py",
           "    _make_exact(d, v, exact_above, vs, fs)\n", "\n", (T_SIMPLIFY, "-k", "exact_above")),
    Mutant("simplify: the scan misses points beyond the largest bound's first cell", "qjulia/meshing/distance.py",
           "    reach = float(ub.max()) * (1.0 + 1e-9) + 1e-300", "    reach = float(ub.min())",
           (T_SIMPLIFY, "-k", "exact_within")),
    Mutant("simplify: accepted on the samples, the certified bound ignored", "qjulia/meshing/repair.py",
           "            ok = max(b.ab, b.ba) <= max_error", "            ok = max(ab, ba) <= max_error",
           (T_HBOUND, "-k", "only_the_samples")),
    Mutant("mesh: the certified bound judges by default (mesh.certify_error ignored)", "qjulia/meshing/stages/simplify.py",
           "                certify = bool(scene.mesh.certify_error)", "                certify = True",
           (T_CERTIFY, "-k", "default")),
    Mutant("mesh: --certify-error / mesh.certify_error ignored", "qjulia/meshing/stages/simplify.py",
           "                certify = bool(scene.mesh.certify_error)", "                certify = False",
           (T_CERTIFY, "-k", "certified")),
    Mutant("bound: the rounding slack dropped", "qjulia/meshing/bound.py",
           "    return Bounds(float(u_ab.max(initial=0.0)) + slack, float(u_ba.max(initial=0.0)) + slack,",
           "    return Bounds(float(u_ab.max(initial=0.0)), float(u_ba.max(initial=0.0)),",
           (T_HBOUND, "-k", "lattice_both_ways")),
    Mutant("bound: the convex fallback skips a corner", "qjulia/meshing/bound.py",
           "    m = 0.0\n    for k in range(3):\n        d2 = _pt_tri_d2(p[k, 0]",
           "    m = 0.0\n    for k in range(2):\n        d2 = _pt_tri_d2(p[k, 0]", (T_HBOUND, "-k", "valley or twins")),
    Mutant("bound: the clipped polygons' corners not all measured", "qjulia/meshing/bound.py",
           "                for k in range(n):\n                    kk = (k + 1) % n",
           "                for k in range(min(n, 3)):\n                    kk = (k + 1) % n", (T_HBOUND, "-k", "lattice or twins")),
    Mutant("bound: the cover kernel skips the boundary-clearance test", "qjulia/meshing/bound.py",
           "                        if _touches(px[k], py[k], px[(k + 1) % 3], py[(k + 1) % 3], sx, sy, ex, ey, margin):",
           "                        if False:", (T_HBOUND, "-k", "shaft")),
    Mutant("bound: the cover twin skips the boundary-clearance test", "qjulia/meshing/bound.py",
           "            if any(not inside[k] and not inside[(k + 1) % 3] and _touches_np(",
           "            if any(False and _touches_np(", (T_HBOUND, "-k", "shaft")),
    Mutant("bound: faces on the other mesh's open edges still count as covered", "qjulia/meshing/bound.py",
           "    ok[hit] = False\n    ub[hit] = np.inf\n", "\n", (T_HBOUND, "-k", "hole")),
    Mutant("pipeline: --max-error in mm 10x too loose", "qjulia/meshing/stages/types.py",
           "            return 0, float(self.max_error_mm), False",
           "            return 0, 10 * float(self.max_error_mm), False", (T_BOUNDS, "-k", "mm")),
    Mutant("pipeline: --max-error in voxels used as half-voxels", "qjulia/meshing/stages/types.py",
           "            return 0, float(self.max_error) * voxel * k_mm, False",
           "            return 0, 2 * float(self.max_error) * voxel * k_mm, False",
           (T_BOUNDS, "-k", "voxels")),
    Mutant("pipeline: dust piece count constant", "qjulia/meshing/stages/types.py",
           "found {bodies} pieces", "found {3} pieces", (T_DUST, "-k", "voxel_components")),
    Mutant("repair: voids counted as pieces", "qjulia/meshing/repair.py",
           "int((vol_c > 0).sum()), int((vol_c < 0).sum()), n_void_drop", "int(counts.size), 0, n_void_drop",
           (T_DUST, "-k", "voids")),
    Mutant("pipeline: voids kept by default", "qjulia/meshing/stages/clean.py",
           "min_faces=ms.min_component_faces, voids=pr.keep_voids)\n    raw.vertices",
           "min_faces=ms.min_component_faces, voids=True)\n    raw.vertices", (T_PRINT, "-k", "voids_are_dropped")),
    Mutant("bed contact: holes counted as islands", "qjulia/meshing/printprep.py",
           "    return abs(total), int((loops * np.sign(total) > 0).sum())", "    return abs(total), int(loops.size)",
           (T_PRINT, "-k", "plane_section")),
    Mutant("repair: genus of all shells at once", "qjulia/meshing/repair.py",
           "    genus = 1 - (nv_c[good] - counts[good] // 2) // 2",
           "    genus = np.full(good.size, 1 - (int(nv_c.sum()) - int(counts.sum()) // 2) // 2)",
           (T_PRINT, "-k", "genus_is_per_body")),
    # ---- print preparation
    Mutant("pipeline: scale taken before the flat base", "qjulia/meshing/stages/scale.py",
           "    vm, k, offset = to_print_mm(s.vertices, job.scene.print.size_mm)",
           "    vm, k, offset = to_print_mm(s.vertices, float(np.ptp(s.vertices, axis=0).max()) * s.k_mm)",
           (T_PRINT, "-k", "flat_base_keeps")),
    Mutant("thickening: balls of 0.4 T", "qjulia/meshing/thickening.py",
           "    return 0.5 * limit + THICKEN_MARGIN_VOX * h", "    return 0.4 * limit + THICKEN_MARGIN_VOX * h",
           (T_PRINT, "-k", "brings_every_region")),
    Mutant("thickening: no sub-blocks added near the core", "qjulia/meshing/thickening.py",
           "    allsub = np.unique(np.concatenate([subs, near]), axis=0)", "    allsub = np.unique(subs, axis=0)",
           (T_PRINT, "-k", "sparse_equals_dense")),
    # (rays cast along the outward normal are no longer a mutant: the grazing re-cast turns
    # them back inward at once, so the chords barely change)
    Mutant("thickness: grazing test with the wrong sign", "qjulia/meshing/printprep.py",
           "        g = hp[-np.einsum(", "        g = hp[np.einsum(",
           (T_PRINT, "-k", "analytic or leave_through")),
    Mutant("hollow: the wall assumed, not measured", "qjulia/meshing/printprep.py",
           "        gaps = point_distances(cvv, v, f)\n", "        gaps = np.full(cvv.shape[0], float(wall))\n",
           (T_PRINT, "-k", "hollow")),
    Mutant("thickness: a grazing hit taken for the exit", "qjulia/meshing/printprep.py",
           "GRAZE_TRIES = 4\n", "GRAZE_TRIES = 0\n", (T_PRINT, "-k", "leave_through")),
    Mutant("survey: the sample's threshold trusted, the 5th percentile never checked", "qjulia/meshing/printprep.py",
           "        if not (need_min or (not rep[\"p5_mm\"] < upto and upto < cap)):", "        if not need_min:",
           (T_SURVEY, "-k", "doubles")),
    Mutant("survey: the minimum from the sample", "qjulia/meshing/printprep.py",
           "    rep.update(method=\"survey\",", "    rep['min_mm'] = float(ts[0])\n    rep.update(method=\"survey\",",
           (T_SURVEY, "-k", "fin")),
    Mutant("survey: the sample's long chords never cast again", "qjulia/meshing/printprep.py",
           "    while np.isfinite(t[inv]).sum() < need and upto < longest:", "    while False:",
           (T_SURVEY, "-k", "top_of_the_median")),
    Mutant("thickness report: the total area summed in chord order", "qjulia/meshing/printprep.py",
           "    total = float(w.sum())   # in index order",
           "    total = float(np.cumsum(w[np.argsort(t, kind='stable')])[-1]) if t.size else 0.0   # in index order",
           (T_SURVEY, "-k", "fin")),
    Mutant("bed contact: a crossing segment joins nothing", "qjulia/meshing/printprep.py",
           "np.stack([inv[:rows.size], inv[rows.size:], inv[rows.size:]], 1)",
           "np.stack([inv[:rows.size], inv[:rows.size], inv[:rows.size]], 1)", (T_PRINT, "-k", "plane_section")),
    Mutant("STL: the whole records buffer written for a short last chunk", "qjulia/meshing/export.py",
           "    rec = np.empty(f.shape[0], _STL_RECORD) if out is None else out[:f.shape[0]]",
           "    rec = np.empty(f.shape[0], _STL_RECORD) if out is None else out", (T_CONS, "-k", "chunk_by_chunk")),
    Mutant("chords: the walk stops after the first cell", "qjulia/meshing/distance.py",
           "        if best <= far or far > smax:", "        if True:", (T_SURVEY, "-k", "twin")),
    Mutant("chords: the plane pre-test passes over straddled planes", "qjulia/meshing/distance.py",
           "if (da > ptol and de > ptol) or (da < -ptol and de < -ptol):", "if (da > ptol or de > ptol) or (da < -ptol and de < -ptol):",
           (T_SURVEY, "-k", "twin")),
    Mutant("chords: the float32 planes' reach left out of the plane pre-test", "qjulia/meshing/distance.py",
           "    ptol = tol + reach", "    ptol = tol", (T_SURVEY, "-k", "float32_planes")),
    Mutant("simplify: the seam pass's faces left in its own ids", "qjulia/meshing/simplify.py",
           "    tri = remap[src[tri]]", "    tri = remap[tri]", ("tests/meshing/test_simplify_ids.py",)),
    Mutant("simplify: the seam pass's parents left in its own ids", "qjulia/meshing/simplify.py",
           "    to[src] = src[par2]", "    to[src] = par2", ("tests/meshing/test_simplify_ids.py",)),
    Mutant("simplify: the seam pass's boundary locks not written back", "qjulia/meshing/simplify.py",
           "    lock[src] = slock", "    pass", ("tests/meshing/test_simplify_ids.py",)),
    Mutant("chords: a sliver's rounded plane kept (no cap)", "qjulia/meshing/distance.py",
           "        if not e <= cap:", "        if False:", (T_SURVEY, "-k", "far_from_the_origin")),
    Mutant("chords: the planes' reach from corner a only", "qjulia/meshing/distance.py",
           "        for k in range(3):\n            w = f[t, k]\n            e = max(e,", "        for k in range(1):\n            w = f[t, k]\n            e = max(e,",
           (T_SURVEY, "-k", "far_from_the_origin")),
    Mutant("chords: the sphere pre-test with half the radius", "qjulia/meshing/distance.py",
           "                rr = np.float64(sph[t, 3]) + tol", "                rr = 0.5 * np.float64(sph[t, 3]) + tol",
           (T_SURVEY, "-k", "twin")),
    Mutant("chords: the sphere pre-test measured from the ray's start only", "qjulia/meshing/distance.py",
           "                w = min(max((ex * dx + ey * dy + ez * dz) * idd, 0.0), seg)", "                w = 0.0",
           (T_SURVEY, "-k", "twin")),
    Mutant("chords: the sphere pre-test's nearest point for unit directions only", "qjulia/meshing/distance.py",
           "                w = min(max((ex * dx + ey * dy + ez * dz) * idd, 0.0), seg)",
           "                w = min(max(ex * dx + ey * dy + ez * dz, 0.0), seg)",
           (T_SURVEY, "-k", "any_length")),
    Mutant("hollow: drill faces on the voxel-centre planes", "qjulia/meshing/printprep.py",
           "        if abs(c - np.rint(c)) < 0.5 * DRILL_OFF_VOX:", "        if False:",
           (T_PRINT, "-k", "drill_faces")),
    Mutant("hollow: the drill wider than the cavity", "qjulia/meshing/printprep.py",
           "    deep = dist >= level + _drill_reach(r, p) + 0.1 * p", "    deep = dist >= level + 0.1 * p",
           (T_PRINT, "-k", "hollow_box")),
    Mutant("repair: the size rule drops small voids", "qjulia/meshing/repair.py",
           "    cav = comp[~body]\n", "    cav = comp[~body & (counts >= min_faces)]\n",
           (T_PRINT, "-k", "small_voids")),
    # ---- exporters read by real consumers
    Mutant("3MF: namespace repeated on the build item", "qjulia/meshing/export.py",
           '<item objectid="1"/>', '<item objectid="1" xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02"/>',
           (T_CONS, "-k", "strict")),
    Mutant("3MF: colour indices without the triangle's pid", "qjulia/meshing/export.py",
           'pid="2" p1="%d"', 'p1="%d"', (T_CONS, "-k", "colours")),
    Mutant("GLB: millimetres", "qjulia/meshing/export.py",
           "[0.0, -1.0, 0.0]]) / 1000.0", "[0.0, -1.0, 0.0]]) / 1.0", (T_CONS, "-k", "glb")),
    Mutant("GLB: z up", "qjulia/meshing/export.py",
           "[[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]", "[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]",
           (T_CONS, "-k", "glb")),
    Mutant("GLB: vertex normals inward", "qjulia/meshing/export.py",
           "n = np.cross(v[fc[:, 1]] - p0, v[fc[:, 2]] - p0)", "n = np.cross(v[fc[:, 2]] - p0, v[fc[:, 1]] - p0)",
           (T_GLB, "-k", "outward")),
    Mutant("GLB: vertex colours written as display values", "qjulia/meshing/export.py",
           "(c[:, :3] / 255.0) ** 2.2 * 65535.0", "(c[:, :3] / 255.0) * 65535.0", (T_GLB, "-k", "linear")),
    Mutant("GLB: material ignores the look's metal", "qjulia/meshing/export.py",
           '"metallicFactor": min(max(float(look.metal), 0.0), 1.0)', '"metallicFactor": 0.0',
           (T_GLB, "-k", "material_follows")),
    Mutant("STL: normals from the float64 vertices", "qjulia/meshing/export.py",
           '    write_chunks(out, nf, _STL_CHUNK, lambda a, b, i: stl_records(v32, f[a:b], bufs[i]).data)',
           '    write_chunks(out, nf, _STL_CHUNK, lambda a, b, i: (lambda r: (r.__setitem__("normal", stl_normals('
           'np.asarray(v, np.float64)[f[a:b]])), r)[1])(stl_records(v32, f[a:b], bufs[i])).data)',
           (T_CONS, "-k", "stl_normals")),
    Mutant("3MF: zip entries stamped with the clock", "qjulia/meshing/export.py",
           "date_time=(1980, 1, 1, 0, 0, 0))", "date_time=__import__('time').localtime()[:6])",
           (T_CONS, "-k", "deterministic")),
    Mutant("3MF: a vertex's tenth digit 5 always rounds up", "qjulia/meshing/export.py",
           "    if r + r > den or (r + r == den and q & np.uint64(1) == np.uint64(1)):", "    if r + r >= den:",
           (T_CHECKS, "-k", "g9_rows")),
    Mutant("3MF: a vertex's exponent guess never raised", "qjulia/meshing/export.py",
           "        if q >= np.uint64(1000000000):\n            e += 1", "        if q >= np.uint64(1000000000):\n            e += 0",
           (T_CHECKS, "-k", "g9_rows")),
    Mutant("3MF: the deflater fed the writer's pieces", "qjulia/meshing/export.py",
           "        n = len(self._buf) // _DEFLATE_BLOCK * _DEFLATE_BLOCK", "        n = len(self._buf)",
           (T_STREAM, "-k", "3mf")),
    # ---- validation of a flat base
    Mutant("validate: cut plane not read from the sidecar", "qjulia/cli/validate.py",
           '        cut_z = None if cut is None else float(cut["z_scene"])', "        cut_z = None",
           (T_CUT, "-k", "validates_against")),
    Mutant("validate: rays from below miss the cut face", "qjulia/validate/report.py",
           "        t[below[face]] = tp[below[face]]", "        t[below[face]] = np.inf",
           (T_CUT, "-k", "exact_cut_ball")),
    # ---- writer
    # ---- writer and output transactions
    Mutant("writer: writes straight to the destination", "qjulia/io/files.py",
           '        tmp = str(target.parent / f".{target.name}.{secrets.token_hex(4)}.part")',
           "        tmp = str(target)\n        _unlink(tmp)", (T_IO,)),
    Mutant("writer: no fsync", "qjulia/io/files.py",
           "            os.fsync(f.fileno())", "            f.flush()", (T_IO,)),
    Mutant("writer: temp file left on failure", "qjulia/io/files.py",
           "                        _unlink(name)", "                        pass", (T_IO,)),
    Mutant("writer: mode of the existing file lost", "qjulia/io/files.py",
           "            os.fchmod(fd, stat.S_IMODE(st.st_mode))", "            os.fchmod(fd, 0o600)", (T_IO,)),
    Mutant("transaction: sidecar renamed first", "qjulia/io/files.py",
           "                    for q in parts:\n                        current = q.path\n                        os.replace",
           "                    for q in reversed(parts):\n                        current = q.path\n                        os.replace",
           (T_TX, "-k", "order")),
    Mutant("transaction: no roll-back of renamed parts", "qjulia/io/files.py",
           "                    _roll_back(done)", "                    pass", (T_TX, "-k", "earlier_parts")),
    Mutant("transaction: signals not held over the renames", "qjulia/io/files.py",
           "                self.old[s] = signal.signal(s, self._defer)", "                pass",
           (T_TX, "-k", "signal_between")),
    Mutant("transaction: a recorded SIGINT does not stop the commit", "qjulia/io/files.py",
           "        interrupt.check()\n\n    def deliver(self, written)", "        pass\n\n    def deliver(self, written)",
           (T_INT, "-k", "every_stage")),
    Mutant("interrupt: KeyboardInterrupt raised inside numba's boxing callback", "qjulia/io/interrupt.py",
           '        if code.co_name == "_numba_unpickle" and mod == "numba.core.serialize":\n            return True',
           '        if code.co_name == "_numba_unpickle" and mod == "numba.core.serialize":\n            return False',
           (T_INT, "-k", "every_stage")),
    Mutant("transaction: no lock", "qjulia/io/files.py",
           "            fcntl.flock(fd, fcntl.LOCK_EX)", "            pass", (T_TX, "-k", "lock_serialises")),
    Mutant("transaction: symlink replaced, not written through", "qjulia/io/files.py",
           "    return Path(os.path.realpath(p))", "    return Path(os.path.abspath(p))",
           (T_TX, "-k", "symlinks")),
    Mutant("sidecar: hash not compared", "qjulia/io/files.py",
           '    if rec is None or rec["sha256"] != digest:', "    if rec is None:",
           (T_TX, "-k", "record_is_checked")),
    Mutant("sidecar: validate does not check the pair", "qjulia/meshing/stages/export.py",
           '        check_file_record(mesh_path, meta["file"], side)', "        pass",
           (T_ROBUST, "-k", "not_the_one")),
    Mutant("sidecar: sidecar path not checked before the work", "qjulia/meshing/stages/export.py",
           '    out, side, *js = check_outputs((path, tuple(MESH_FORMATS)), (side, (".json",)), (json, (".json",)))',
           '    out, *js = check_outputs((path, tuple(MESH_FORMATS)), (json, (".json",)))',
           (T_ROBUST, "-k", "sidecar_path")),
    Mutant("progress: compile events not counted", "qjulia/io/progress.py",
           "            def on_end(self, ev):\n                tally.ended()", "            def on_end(self, ev):\n                pass",
           (T_PROGRESS, "-k", "compil")),
    Mutant("progress: compile time counted in the running phase", "qjulia/io/progress.py",
           "            self.current.compile_s += seconds", "            pass", (T_PROGRESS, "-k", "slow_compile")),
    Mutant("progress: the compile line at every compilation", "qjulia/io/progress.py",
           "        if not self._said_compiling:\n            self._said_compiling = True\n            self.on_compiling(kernel)",
           "        if True:\n            self._said_compiling = True\n            self.on_compiling(kernel)",
           (T_PROGRESS, "-k", "slow_compile")),
    Mutant("progress: a compile line with no compilation", "qjulia/io/progress.py",
           "        if not self._closed and self.compiled:", "        if not self._closed:", (T_CPROG, "-k", "warm")),
    Mutant("progress: the reference render of --measure-error silent", "qjulia/cli/render.py",
           'cache_dir=cache_dir,\n                progress=lambda k: Prefixed(progress, f"reference {k}"))',
           "cache_dir=cache_dir,\n                progress=None)", (T_CPROG, "-k", "measure_error")),
    Mutant("progress: the workers' compilations not counted", "qjulia/distributed/engine.py",
           "    return res, k1 - k0, c1 - c0", "    return res, 0, 0.0",
           ("tests/distributed/test_engine.py", "-k", "counts_what")),
    Mutant("progress: a task counts the compilations of the process's other threads", "qjulia/distributed/engine.py",
           "    k0, c0 = tally.of_thread()\n    res = fn(*args)\n    k1, c1 = tally.of_thread()",
           "    k0, c0 = tally.kernels, tally.cpu_seconds\n    res = fn(*args)\n    k1, c1 = tally.kernels, tally.cpu_seconds",
           ("tests/distributed/test_engine.py", "-k", "other_threads")),
    Mutant("dask: a new kind of task on a cold cluster starts on every worker at once", "qjulia/distributed/meshjob.py",
           "    if alone:\n        tasks = list(tasks)", "    if False:\n        tasks = list(tasks)",
           ("tests/distributed/test_engine.py", "-k", "new_kind")),
    Mutant("numba start: a cached kernel's load refreshes numba's whole target context", "qjulia/fractal/numba_start.py",
           "    if _SKIP:\n        _light_cache_loads()", "    if _SKIP:\n        pass",
           ("tests/cli/test_startup.py", "-k", "only_what")),
    Mutant("dask: a warm cluster runs the first task of every new kind alone", "qjulia/distributed/meshjob.py",
           "                engine.cache_warm = True", "                pass",
           ("tests/distributed/test_engine.py", "-k", "new_kind")),
    Mutant("dask: the face target's probe tasks share one key", "qjulia/distributed/meshjob.py",
           '[f"target-{i}" for i in range(len(tasks))]', '["target"] * len(tasks)',
           ("tests/distributed/test_bricked.py", "-k", "face_target_on_a_cluster")),
    Mutant("dask: a worker's numba pool keeps the size read before the nanny's env", "qjulia/distributed/numba_env.py",
           "        parallel.NUM_THREADS = parallel.get_thread_count()", "        pass",
           ("tests/distributed/test_engine.py", "-k", "driver_imported")),
    Mutant("progress: bricks say nothing until one ends", "qjulia/distributed/meshjob.py",
           '                ph.note(f"{what} {ph.done + 1} of {ph.total} running")', "                pass",
           (T_CPROG, "-k", "bricked")),
    Mutant("progress: trace phase not over the rays", "qjulia/rendering/pipeline.py",
           'progress=rep.phase("trace", total=dirs.shape[0] * dirs.shape[1], unit="ray"),',
           'progress=None,', (T_PROGRESS, "-k", "trace_over")),
    # ---- numpy twins and the tracer wrapper
    Mutant("twin: de_points calls the numba kernel", "qjulia/fractal/reference.py",
           "    return orbit(pts, c, origin, basis, it, bail, fault_of(P))",
           "    from .kernels import de_points as _k\n    out = (np.empty(len(pts)), np.empty(len(pts), np.int64), "
           "np.empty(len(pts)))\n    _k(np.ascontiguousarray(pts, np.float64), P, *out)\n    return out",
           (T_TWINS, "-k", "without_numba")),
    Mutant("twin: shadow rays pass NaN", "qjulia/fractal/reference.py",
           "        blocked = ~(d > eps) | (d == np.inf)", "        blocked = d <= eps", (T_TWINS, "-k", "shadow")),
    Mutant("tracer: numpy backend takes numba normals", "qjulia/march/tracer.py",
           "method=settings.normals, h=h, backend=backend)", "method=settings.normals, h=h)",
           (T_TWINS, "-k", "without_numba")),
    Mutant("tracer: dust step scale 0.5", "qjulia/march/tracer.py",
           "DUST_STEP_SCALE = 0.4", "DUST_STEP_SCALE = 0.5", (T_GOLDEN, "-k", "dust")),
    Mutant("tracer: normal-less hits face away from the eye", "qjulia/march/tracer.py",
           "        n[bad] = -d2[hi][bad]", "        n[bad] = d2[hi][bad]", (T_ORACLES, "-k", "face_the_eye")),
    # ---- shading
    # the numpy twin of the shading kernel (the numba backend renders with the kernel)
    Mutant("shade: specular term halved", "qjulia/rendering/shade.py",
           "+ specular * sc * spec[..., None])", "+ 0.5 * specular * sc * spec[..., None])", (T_SHADEK,)),
    Mutant("shade kernel: specular term halved", "qjulia/rendering/kernels.py",
           "    specular = Q[_SPEC]\n", "    specular = 0.5 * Q[_SPEC]\n", (T_GOLDEN, "-k", "golden_render")),
    Mutant("shade kernel: iteration colours at half the count", "qjulia/rendering/kernels.py",
           "mi = max(float(int(Q[_MAXIT])), 1.0)", "mi = 2.0 * max(float(int(Q[_MAXIT])), 1.0)",
           (T_MAPS, "-k", "colours")),
    Mutant("hit surface: normal-less hits face away from the eye", PK,
           "out_n[i, 0] = -f[_X * W + l]", "out_n[i, 0] = f[_X * W + l]", (T_ORACLES, "-k", "face_the_eye")),
    Mutant("hit surface: hit points with an FMA (another rounding than numpy's)", PK,
           "    return e + _opaque(t * d)", "    return e + t * d",
           ("tests/fractal/test_packets.py", "-k", "hit_surface and bench")),
    Mutant("shade kernel: the polynomial cos without its quadrant's sign", "qjulia/rendering/kernels.py",
           "    return c if ((q + 1) & 2) == 0 else -c", "    return c", ("tests/rendering/test_shade_math.py",)),
    Mutant("shade kernel: the polynomial pow without x^0 = 1", "qjulia/rendering/kernels.py",
           "    return v if y != 0.0 else 1.0", "    return v", ("tests/rendering/test_shade_math.py",)),
    Mutant("shade kernel: a block of columns numbers its hits from the row's first", "qjulia/rendering/kernels.py",
           "k = hn[i] - hb[i]", "k = hn[i] - row0[r]", (T_SHADEK, "-k", "blocks")),
    Mutant("shade kernel: every hit of a sample row takes the row's first visibility", "qjulia/rendering/kernels.py",
           "                        hn[i] += 1\n", "", (T_SHADEK, "-k", "soft")),
    Mutant("render: no shadow rays from faces the light reaches at a slant", PK,
           "+ _opaque(nz * lz) > 0.0):", "+ _opaque(nz * lz) > 0.3):", (T_SHADEK, "-k", "reaches")),
    Mutant("render: shadow rays start inside the surface (offset against the normal)", PK,
           "                                px = _ray_point(px, off, nx)", "                                px = _ray_point(px, -off, nx)",
           ("tests/fractal/test_packets.py", "-k", "hit_shadows")),
    Mutant("shade: step-count percentiles from the histogram without the between-counts fallback",
           "qjulia/rendering/shade.py", "        if np.array_equal(a, b):", "        if True:",
           ("tests/rendering/test_looks.py", "-k", "count_percentiles")),
    Mutant("shade: depth map not inverted", "qjulia/rendering/shade.py",
           '    if mode == "depth":\n        x = 1.0 - x', '    if mode == "depth":\n        x = x', (T_MAPS, "-k", "depth")),
    Mutant("render: iteration colours at half the count", "qjulia/rendering/pipeline.py",
           "return shade.palette(hits.escape[hit] / max(int(max_iterations), 1), look.palette)",
           "return shade.palette(0.5 * hits.escape[hit] / max(int(max_iterations), 1), look.palette)",
           (T_SHADEK, "-k", "iterations")),
    Mutant("render: soft and hard shadows swapped", "qjulia/rendering/pipeline.py",
           'soft=rs.shadows == "soft"', 'soft=rs.shadows == "hard"', (T_GOLDEN, "-k", "golden_render")),
    # ---- validation
    Mutant("validate: IoU over the march mask only", "qjulia/validate/metrics.py",
           "    iou = float(inter.sum() / union.sum()) if union.any() else 1.0",
           "    iou = float(inter.sum() / m_mask.sum()) if union.any() else 1.0", (T_VORA, "-k", "iou")),
    Mutant("validate: depth p95 not part of the verdict", "qjulia/validate/report.py",
           "vm.passed = (vm.iou >= min_iou and vm.depth_p95 <= max_depth_err",
           "vm.passed = (vm.iou >= min_iou and 0.0 <= max_depth_err", (T_VORA, "-k", "depth")),
    Mutant("validate: shifted mesh passes (IoU bound 0.9)", "qjulia/validate/report.py",
           "DEFAULT_MIN_IOU = 0.99", "DEFAULT_MIN_IOU = 0.9", (T_VAL, "-k", "negative")),
    # ---- command line
    Mutant("cli: --max-error 0.3mm read as voxels", "qjulia/cli/mesh.py",
           "        if text.endswith(\"mm\"):\n            max_error_mm = val",
           "        if text.endswith(\"mm\"):\n            max_error = val", (T_BOUNDS, "-k", "cli")),
    Mutant("cli: bad input exits 1", "qjulia/cli/main.py",
           "        return 2\n", "        return 1\n", (T_CLI, "-k", "bad")),
    Mutant("cli: --colors accepted for STL", "qjulia/cli/mesh.py",
           "    if args.colors and out.suffix.lower() not in COLOR_FORMATS:", "    if False:",
           (T_PFLAGS, "-k", "bad_print_flags")),
    Mutant("cli: interrupt exits 1", "qjulia/cli/main.py",
           "        except KeyboardInterrupt:\n            print(_interrupted(sigint.written), file=sys.stderr)\n            return 130",
           "        except KeyboardInterrupt:\n            print(_interrupted(sigint.written), file=sys.stderr)\n            return 1",
           (T_CLI, "-k", "interrupt")),
    Mutant("cli: output extension not checked", "qjulia/io/files.py",
           "    if allowed is not None and p.suffix.lower() not in allowed:", "    if False:",
           (T_CLI, "-k", "bad_output")),
    Mutant("cli: negative --seed reaches numpy", "qjulia/cli/common.py",
           "    if args.seed < 0:", "    if args.seed < -10:", (T_ROBUST, "-k", "negative_seed")),
    Mutant("cli: mesh --validate setup checked after the meshing", "qjulia/cli/mesh.py",
           "            check_setup()", "            pass", (T_ROBUST, "-k", "without_pyrender")),
    Mutant("cli: mesh bounds far beyond the set accepted", "qjulia/meshing/plan.py",
           "    if across < MIN_VOXELS_ACROSS:", "    if across < 0:", (T_ROBUST, "-k", "bounds_far")),
    Mutant("scene: deep TOML nesting not caught", "qjulia/scene.py",
           "        except RecursionError:   # tomllib parses", "        except ZeroDivisionError:   # tomllib parses",
           (T_ROBUST, "-k", "nested")),
    # ==== issue 25, tests that bite: the numbers in reports ("reported numbers")
    Mutant("reported numbers: depth percentiles from the unsorted errors", "qjulia/validate/metrics.py",
           "    q = np.percentile(dz, [50, 95]) if dz.size else (0.0, 0.0)",
           "    q = (dz[dz.size // 2], dz[int(0.95 * (dz.size - 1))]) if dz.size else (0.0, 0.0)",
           (T_NUMBERS, "-k", "depth_percentiles")),
    Mutant("reported numbers: depth median is the mean", "qjulia/validate/metrics.py",
           "    q = np.percentile(dz, [50, 95]) if dz.size else (0.0, 0.0)",
           "    q = (dz.mean(), np.percentile(dz, 95)) if dz.size else (0.0, 0.0)",
           (T_NUMBERS, "-k", "depth_percentiles")),
    Mutant("reported numbers: depth errors over the union", "qjulia/validate/metrics.py",
           "    dz = np.abs(m_t[inter] - s_t[inter]) / voxel", "    dz = np.abs(m_t[union] - s_t[union]) / voxel",
           (T_NUMBERS, "-k", "depth_percentiles")),
    Mutant("reported numbers: depth errors in scene units", "qjulia/validate/metrics.py",
           "    dz = np.abs(m_t[inter] - s_t[inter]) / voxel", "    dz = np.abs(m_t[inter] - s_t[inter])",
           (T_NUMBERS, "-k", "depth_percentiles")),
    Mutant("reported numbers: boundary distance to the own silhouette", "qjulia/validate/metrics.py",
           "    for wrong, other in ((mo, s_mask), (so, m_mask)):", "    for wrong, other in ((mo, m_mask), (so, s_mask)):",
           (T_NUMBERS, "-k", "boundary")),
    Mutant("reported numbers: boundary mean of the two sides' means", "qjulia/validate/metrics.py",
           "                       boundary_mean_px=float(d.mean()) if d.size else 0.0,",
           "                       boundary_mean_px=float(np.mean([x.mean() for x in dists])) if d.size else 0.0,",
           (T_NUMBERS, "-k", "boundary")),
    Mutant("reported numbers: no-silhouette distance is the image height", "qjulia/validate/metrics.py",
           "float(max(m_mask.shape))", "float(m_mask.shape[0])", (T_NUMBERS, "-k", "boundary")),
    Mutant("reported numbers: signed vertex level error", "qjulia/validate/metrics.py",
           "    e = np.abs(de - level) / voxel", "    e = (de - level) / voxel", (T_NUMBERS, "-k", "vertex_level")),
    Mutant("reported numbers: a pixel needs more than half its samples", "qjulia/validate/accuracy.py",
           "    ph = cnt * 2 >= n * n", "    ph = cnt * 2 > n * n", (T_NUMBERS, "-k", "per_pixel")),
    Mutant("reported numbers: half the samples by integer division", "qjulia/validate/accuracy.py",
           "    ph = cnt * 2 >= n * n", "    ph = cnt >= n * n // 2", (T_NUMBERS, "-k", "per_pixel")),
    Mutant("reported numbers: pixel depth averaged over all samples", "qjulia/validate/accuracy.py",
           "tt / np.maximum(cnt, 1)", "tt / (n * n)", (T_NUMBERS, "-k", "per_pixel")),
    Mutant("reported numbers: depth footprint at the render's depth", "qjulia/validate/accuracy.py",
           "(ref.t[both] * ref.pixel_angle)", "(t[both] * ref.pixel_angle)", (T_NUMBERS, "-k", "render_errors")),
    Mutant("reported numbers: mesh p99 from the unsorted distances", "qjulia/validate/accuracy.py",
           '        out[f"p99_{tag}_mm"] = float(np.percentile(d, 99))',
           '        out[f"p99_{tag}_mm"] = float(d[int(0.99 * (d.size - 1))])', (T_NUMBERS, "-k", "p99")),
    Mutant("reported numbers: budget ignores the print size", "qjulia/validate/budget.py",
           "    scale = float(scene.print.size_mm) / 80.0", "    scale = 1.0", (T_NUMBERS, "-k", "mesh_budget")),
    Mutant("reported numbers: budget size ratio inverted", "qjulia/validate/budget.py",
           "    scale = float(scene.print.size_mm) / 80.0", "    scale = 80.0 / float(scene.print.size_mm)",
           (T_NUMBERS, "-k", "mesh_budget")),
    Mutant("reported numbers: budget share of the grid and the simplifier swapped", "qjulia/validate/budget.py",
           '    room = (1.0 - mm["simplify_share"]) * tolerance_mm', '    room = mm["simplify_share"] * tolerance_mm',
           (T_NUMBERS, "-k", "mesh_budget")),
    Mutant("reported numbers: the simplifier gets the whole budget", "qjulia/validate/budget.py",
           "    simp = max(tolerance_mm - raw, 0.0)",
           "    simp = max(tolerance_mm, 0.0)", (T_NUMBERS, "-k", "mesh_budget")),
    Mutant("reported numbers: budget held flat below the coarsest resolution", "qjulia/validate/budget.py",
           "            return float(math.exp(lh[0] + first * (x - ln[0])))", "            return float(math.exp(lh[0]))",
           (T_NUMBERS, "-k", "mesh_budget")),
    Mutant("mesh budget: a measured miss is not meshed again", "qjulia/validate/budget.py",
           '        if meas["max_mm"] <= tolerance_mm or len(tries) > retries or info["resolution"] >= 4096:',
           '        if True:', (T_BUDGET, "-k", "meet_mesh")),
    Mutant("mesh budget: meshed at the default half-voxel level", "qjulia/validate/budget.py",
           "    return dataclasses.replace(scene, mesh=dataclasses.replace(ms, level=BUDGET_LEVEL_VOXELS * h))",
           "    return dataclasses.replace(scene, mesh=ms)", (T_BUDGET, "-k", "probed")),
    Mutant("render budget: a miss may retry a coarser setting", "qjulia/validate/budget.py",
           '          and s[0] <= p["candidate"][0] <= max_ssaa and p["candidate"][1] <= s[1] and p["candidate"][2] >= s[3]\n',
           '          and p["candidate"][0] <= max_ssaa\n', (T_BUDGET, "-k", "shifts_the_predictions")),
    Mutant("render budget: the model's next try ignores the ssaa cap", "qjulia/validate/budget.py",
           'and s[0] <= p["candidate"][0] <= max_ssaa and', 'and s[0] <= p["candidate"][0] and',
           (T_BUDGET, "-k", "shifts_the_predictions")),
    Mutant("render budget: an uncertified figure counts as met", "qjulia/validate/budget.py",
           "    return bool(cert and psnr >= target)", "    return bool(psnr >= target)",
           (T_BUDGET, "-k", "uncertified_figure_over")),
    Mutant("render budget: an uncertified figure over the target is not measured further", "qjulia/validate/budget.py",
           "    if m.certified or not m.psnr_db >= target:", "    if True:",
           (T_BUDGET, "-k", "uncertified_figure_over")),
    Mutant("render budget report: the exhaustive search takes uncertified figures", "tools/speed_vs_error.py",
           "        if B.meets(m, target) and (cost is None", '        if r["psnr_db"] >= target and (cost is None',
           ("tests/tools/test_speed_vs_error.py", "-k", "exhaustive")),
    Mutant("render budget: no cost cap (every uncertified try over the target measured further)", "qjulia/validate/budget.py",
           "        held = wants and extended >= EXTENDED_TRIES_MAX        # the cap: judged by its own measurement",
           "        held = False", (T_BUDGET, "-k", "uncertified_figure_over")),
    Mutant("render budget report: the rule's extra reference levels not in a budget's cost", "tools/speed_vs_error.py",
           '        ev = info["de_evals_total"] + info["probe_de_evals"] + info["extra_de_evals"]',
           '        ev = info["de_evals_total"] + info["probe_de_evals"]',
           ("tests/tools/test_speed_vs_error.py", "-k", "cost_counts")),
    Mutant("render budget: a level a later try's own measurement reached counted as the rule's extra", "qjulia/validate/budget.py",
           '           "extra_reference_levels": sorted(k for k in extra_de if k not in plain_levels),',
           '           "extra_reference_levels": sorted(extra_de),',
           (T_BUDGET, "-k", "later_try_reached")),
    Mutant("render budget report: a reference level two tries reached paid twice", "tools/speed_vs_error.py",
           "            own = sorted({k for x in labels for k in _own_levels(rows[x])})",
           "            own = [k for x in labels for k in _own_levels(rows[x])]",
           ("tests/tools/test_speed_vs_error.py", "-k", "every_reference_level_once")),
    Mutant("render budget report: the cheapest row's certificate levels not in its cost", "tools/speed_vs_error.py",
           '            c = r["de_evals"] + own + ext', '            c = r["de_evals"] + ext',
           ("tests/tools/test_speed_vs_error.py", "-k", "every_reference_level_once")),
    Mutant("render budget report: a swept row met by its extension does not pay for it", "tools/speed_vs_error.py",
           "        m, extra = judged_row(r, s, target, cache)\n        if B.meets(m, target) and (cost is None",
           "        m, extra = judged_row(r, s, target, cache)[0], 0\n        if B.meets(m, target) and (cost is None",
           ("tests/tools/test_speed_vs_error.py", "-k", "cost_counts")),
    Mutant("render budget: the first choice ignores the ssaa cap", "qjulia/validate/budget.py",
           'if max_ssaa is None or p["candidate"][0] <= max_ssaa] or preds', '] or preds',
           (T_BUDGET, "-k", "every_try")),
    Mutant("render budget probe: the lattice at the pixel angle's threshold", "qjulia/validate/budget.py",
           "    return (n, e / s, it)", "    return (n, e, it)", (T_BUDGET, "-k", "lattice_rays")),
    Mutant("render budget probe: the lattice shaded with its own shadow offset", "qjulia/validate/budget.py",
           "        return dataclasses.replace(stats, shadow_eps=max(stats.shadow_eps / st, SHADOW_EPS_MIN))",
           "        return stats", (T_BUDGET, "-k", "shades_as_the_image")),
    Mutant("render budget probe: grad_mse at the lattice's pitch", "qjulia/validate/budget.py",
           " / max(gn, 1) / st ** GRAD_PITCH_EXPONENT", " / max(gn, 1)", (T_BUDGET, "-k", "grad_feature")),
    Mutant("render budget probe: no rows past the edge under the narrowest fov", "qjulia/validate/budget.py",
           "        h += 2\n", "", (T_BUDGET, "-k", "valid_for_any")),
    Mutant("reference ladder: ssaa 16 at every level past 7 (one sample grid)", "qjulia/validate/reference.py",
           "LADDER_SSAA[-1] + k - len(LADDER_SSAA) + 1", "LADDER_SSAA[-1]", (T_REF, "-k", "ladder_refines")),
    Mutant("surface errors: the refinement walks one direction", "qjulia/validate/surface.py",
           "    u = sphere_directions(int(k))\n", "    u = sphere_directions(int(k))[:1]\n", (T_SURF, "-k", "refine")),
    Mutant("reported numbers: print scale from the x side", "qjulia/meshing/stages/scale.py",
           "    scale = size_mm / float((hi - lo).max())", "    scale = size_mm / float(hi[0] - lo[0])",
           (T_PNUM, "-k", "to_print_mm")),
    Mutant("reported numbers: print centred on the points' mean", "qjulia/meshing/stages/scale.py",
           "    center = 0.5 * (hi + lo)", "    center = v.mean(axis=0)", (T_PNUM, "-k", "to_print_mm")),
    Mutant("reported numbers: print centred in z, not on the bed", "qjulia/meshing/stages/scale.py",
           "    offset = np.array([-center[0], -center[1], -lo[2]]) * scale",
           "    offset = np.array([-center[0], -center[1], -center[2]]) * scale", (T_PNUM, "-k", "to_print_mm")),
    Mutant("reported numbers: print offset in scene units", "qjulia/meshing/stages/scale.py",
           "    offset = np.array([-center[0], -center[1], -lo[2]]) * scale",
           "    offset = np.array([-center[0], -center[1], -lo[2]])", (T_PNUM, "-k", "to_print_mm")),
    Mutant("reported numbers: bed section above z = 0, not the lowest point", "qjulia/meshing/printprep.py",
           "plane_section(v, f, float(lo[2]) + 0.5 * layer)", "plane_section(v, f, 0.5 * layer)",
           (T_PNUM, "-k", "lifted or wedge")),
    Mutant("reported numbers: bed section a whole layer up", "qjulia/meshing/printprep.py",
           "plane_section(v, f, float(lo[2]) + 0.5 * layer)", "plane_section(v, f, float(lo[2]) + layer)",
           (T_PNUM, "-k", "wedge")),
    Mutant("reported numbers: square bed footprint", "qjulia/meshing/printprep.py",
           '"footprint_mm2": float((hi[0] - lo[0]) * (hi[1] - lo[1]))', '"footprint_mm2": float((hi[0] - lo[0]) ** 2)',
           (T_PNUM, "-k", "lifted or feet")),
    # ==== issue 25: one-sided acceptance and labelling logic ("acceptance and labelling")
    Mutant("acceptance and labelling: simplification judged on the way back alone", "qjulia/meshing/repair.py",
           "    if max(ab, ba) <= max_error and fs.shape[0] < f.shape[0]:",
           "    if ba <= max_error and fs.shape[0] < f.shape[0]:", (T_ACCEPT,)),
    Mutant("acceptance and labelling: simplification judged on the way out alone", "qjulia/meshing/repair.py",
           "    if max(ab, ba) <= max_error and fs.shape[0] < f.shape[0]:",
           "    if ab <= max_error and fs.shape[0] < f.shape[0]:", (T_ACCEPT,)),
    Mutant("acceptance and labelling: simplification accepted with as many faces", "qjulia/meshing/repair.py",
           "    if max(ab, ba) <= max_error and fs.shape[0] < f.shape[0]:",
           "    if max(ab, ba) <= max_error and fs.shape[0] <= f.shape[0]:", (T_ACCEPT,)),
    Mutant("acceptance and labelling: simplification accepted without the predicate", "qjulia/meshing/repair.py",
           '        ok = chk.ok\n', '        ok = True\n', (T_ACCEPT,)),
    Mutant("bricked thickening: the halo misses the chords", "qjulia/distributed/meshjob.py",
           "    return thicken_reach(thicken_radius(limit, h), h) + 1.5 * limit + THIN_HALO_EXTRA_VOX * h",
           "    return thicken_reach(thicken_radius(limit, h), h)", K_THICKB),
    Mutant("bricked thickening: a vertex on a brick face owned by both bricks", "qjulia/distributed/bricks.py",
           "            own = np.all((cell >= lo * sb) & (cell < hi * sb), axis=1)",
           "            own = np.all((cell >= lo * sb) & (cell <= hi * sb), axis=1)",
           K_THICKB),
    Mutant("bricked thickening: bricks reached only by the balls left out", "qjulia/distributed/meshjob.py",
           "    todo = set(act)\n    if core.shape[0]:", "    todo = set(act)\n    if False:",
           K_THICKB),
    Mutant("acceptance and labelling: stitch labels seams by two corners", "qjulia/distributed/bricks.py",
           '        vp[p["faces"][:, 2]] = p["face_piece"]\n', "", (T_STITCH,)),
    Mutant("acceptance and labelling: stitch labels seams by the first corner", "qjulia/distributed/bricks.py",
           '        vp[p["faces"][:, 1]] = p["face_piece"]\n        vp[p["faces"][:, 2]] = p["face_piece"]\n', "",
           (T_STITCH,)),
    Mutant("seam pass: the cube lookup misses the cubes a point reaches along z", "qjulia/distributed/bricks.py",
           "                    for dz in range(span[i, 2]):",
           "                    for dz in range(1):",
           ("tests/distributed/test_seams.py", "-k", "twin")),
    Mutant("acceptance and labelling: outputs compared as given", "qjulia/io/files.py",
           "        t = _target(p)\n        if t in seen:", "        t = p\n        if t in seen:",
           (T_DUPS, "-k", "spelled or symlink or sidecar")),
    Mutant("acceptance and labelling: outputs compared case-folded", "qjulia/io/files.py",
           "        t = _target(p)\n        if t in seen:", "        t = Path(str(_target(p)).lower())\n        if t in seen:",
           (T_DUPS, "-k", "case")),
    Mutant("acceptance and labelling: seed lines at block corners from 48", "qjulia/meshing/sampling.py",
           "    return max(1, bs // 2 if n >= 48 else bs // 4)", "    return max(1, bs if n >= 48 else bs // 4)",
           (T_SEEDS, "-k", "exactly")),
    Mutant("acceptance and labelling: seed lines at half a block below 48", "qjulia/meshing/sampling.py",
           "    return max(1, bs // 2 if n >= 48 else bs // 4)", "    return max(1, bs // 2)",
           (T_SEEDS, "-k", "exactly")),
    Mutant("acceptance and labelling: seed lines along two axes", "qjulia/meshing/sampling.py",
           "    for axis in range(3):\n        starts = _line_starts(grid.n, spacing, axis)",
           "    for axis in range(2):\n        starts = _line_starts(grid.n, spacing, axis)", (T_SEEDS, "-k", "exactly")),
    Mutant("acceptance and labelling: seed edge on a block face only in the block above", "qjulia/meshing/sampling.py",
           "        for d0 in (-1, 0):", "        for d0 in (0,):", (T_SEEDS, "-k", "exactly")),
    Mutant("acceptance and labelling: seed march without its safety factor", "qjulia/meshing/sampling.py",
           "level, nudge, step_scale, near, P, edges, count, ev)", "level, nudge, 1.0, near, P, edges, count, ev)",
           (T_SEEDS, "-k", "exactly")),
    # ==== issue 25: bugs that only show with non-default settings ("non-default settings")
    Mutant("non-default settings: sub-sample centres off with ssaa > 1", "qjulia/march/camera.py",
           "        cols = (ci + 0.5) / n - 0.5 * self.width", "        cols = ci / n + 0.5 - 0.5 * self.width",
           (T_RMATRIX, "-k", "hit_mask")),
    Mutant("non-default settings: downsample with height and width swapped", "qjulia/rendering/shade.py",
           "    h, w, c = img.shape[0] // n, img.shape[1] // n, img.shape[2]",
           "    w, h, c = img.shape[0] // n, img.shape[1] // n, img.shape[2]",
           ("tests/rendering/test_shade_kernel.py", "-k", "non_square")),
    Mutant("non-default settings: slice offset along the first basis vector", "qjulia/scene.py",
           "        return self.slice * normal, basis", "        return self.slice * basis[0], basis",
           (T_RMATRIX, "-k", "hit_mask")),
    Mutant("non-default settings: slice normal the k axis on a rotated basis", "qjulia/scene.py",
           "        normal = _complement(basis)", "        normal = np.eye(4)[3]", (T_RMATRIX, "-k", "hit_mask")),
    Mutant("non-default settings: twin marks exhausted rays as misses", "qjulia/fractal/reference.py",
           "    status[live] = EXHAUSTED", "    status[live] = MISS", (T_RMATRIX, "-k", "numpy_twin")),
    Mutant("non-default settings: twin one step short", "qjulia/fractal/reference.py",
           "    for _ in range(max_steps):\n        if live.size == 0:",
           "    for _ in range(max_steps - 1):\n        if live.size == 0:", (T_RMATRIX, "-k", "numpy_twin")),
    Mutant("non-default settings: exhausted rays are misses", "qjulia/march/tracer.py",
           "    hit = status != MISS", "    hit = (status != MISS) & (status != 2)", (T_RMATRIX, "-k", "numpy_twin")),
    Mutant("non-default settings: exhausted rays not counted", "qjulia/rendering/pipeline.py",
           '"exhausted_rays": int((hits.status == 2).sum()),', '"exhausted_rays": int((hits.status == 1).sum()),',
           (T_RMATRIX, "-k", "numpy_twin")),
    Mutant("non-default settings: exhausted rays miscounted (a tile's are the render's)", "qjulia/rendering/pipeline.py",
           '"exhausted_rays": int((hits.status == 2).sum())', '"exhausted_rays": int((hits.status == 1).sum())',
           (T_RMATRIX, "-k", "numpy_twin_equals")),
    Mutant("non-default settings: print size taken as 80 mm", "qjulia/meshing/stages/scale.py",
           "    vm, k, offset = to_print_mm(s.vertices, job.scene.print.size_mm)",
           "    vm, k, offset = to_print_mm(s.vertices, 80.0)",
           (T_MMATRIX, "-k", "print_size")),
    Mutant("non-default settings: encoder looked up by the extension as typed", "qjulia/meshing/export.py",
           "        return MESH_FORMATS[ext.lower()]", "        return MESH_FORMATS[ext]", (T_MMATRIX, "-k", "upper_case")),
    Mutant("non-default settings: mesh file checked by the extension as typed", "qjulia/io/sniff.py",
           "    ext = p.suffix.lower()\n    want = _NAMES.get(ext)", "    ext = p.suffix\n    want = _NAMES.get(ext)",
           (T_MMATRIX, "-k", "upper_case")),
    Mutant("non-default settings: GLB metres read on '.glb' only", "qjulia/cli/validate.py",
           '    if mpath.suffix.lower() == ".glb":', '    if mpath.suffix == ".glb":', (T_MMATRIX, "-k", "cli_writes")),
    Mutant("non-default settings: bricked job simplifies with simplify=False", "qjulia/meshing/stages/types.py",
           "        if not self.simplify:\n            return 0, None, False",
           "        if False:\n            return 0, None, False",
           (T_MMATRIX, "-k", "raw_bricks")),
    Mutant("non-default settings: --no-simplify not passed to the bricked job", "qjulia/cli/mesh.py",
           "max_error_mm=max_error_mm, simplify=_simplify(args, budget, max_error_mm), colors=args.colors,\n"
           "                                            cache=",
           "max_error_mm=max_error_mm, colors=args.colors,\n                                            cache=",
           (T_MMATRIX, "-k", "cli_no_simplify")),
    # ---- DE evaluation counts (issue #23: the cost figures are the evaluations that ran)
    Mutant("counts: a shadow ray counted once, not per DE evaluation", "qjulia/march/tracer.py",
           "        return (out, int(steps.sum(dtype=np.int64))) if with_steps else out",
           "        return (out, int(steps.size)) if with_steps else out",
           (T_DEEV, "-k", "render_counts")),
    Mutant("counts: the stats' ao samples not counted", "qjulia/rendering/pipeline.py",
           '            kw["de_evals"] = int(de.size)\n', "", (T_DEEV, "-k", "stats_pass")),
    Mutant("counts: render_setting's stats pass not counted", "qjulia/validate/reference.py",
           "        st = image_stats(s, iterations=it, backend=backend)\n        ev += st.de_evals\n",
           "        st = image_stats(s, iterations=it, backend=backend)\n", (T_DEEV, "-k", "reference_setting")),
    Mutant("counts: packet shadow rays count one evaluation short", PK,
           "out_steps[int(f[_ID * W + l])] = int(f[_STEPS * W + l])",
           "out_steps[int(f[_ID * W + l])] = int(f[_STEPS * W + l]) - 1",
           ("tests/fractal/test_packets.py", "-k", "packet_shadows_match_scalar")),
    Mutant("counts: the framing probe's evaluations not counted", "qjulia/march/framing.py",
           "        evals += int(steps.sum())\n", "", (T_DEEV, "-k", "framing_and_detail")),
    Mutant("reference chain: a level may share a ninth of its samples with a candidate's grid", "qjulia/validate/reference.py",
           "        while (shared_fraction(n, prev) > 0 or any(shared_fraction(n, r) >= SHARE_MAX for r in grids)\n",
           "        while (shared_fraction(n, prev) > 0\n", (T_REF, "-k", "one_reference_chain")),
    Mutant("reference chain: a level may share samples with the level below", "qjulia/validate/reference.py",
           "        while (shared_fraction(n, prev) > 0 or any(", "        while (False or any(",
           (T_REF, "-k", "one_reference_chain")),
    Mutant("reference chain: memoised once (frozen at the first call's rules)", "qjulia/validate/reference.py",
           "    chain = _CHAINS.setdefault((tuple(CANDIDATE_GRIDS), float(SHARE_MAX), tuple(LADDER_SSAA), int(RENDER_MAX_SSAA)), [])",
           "    chain = _CHAINS.setdefault((), [])", (T_REF, "-k", "follows_its_rules")),
    Mutant("reference chain: any ssaa renderable (a prime renders at n times the width)", "qjulia/validate/reference.py",
           "    return _split_ssaa(n)[0] <= -(-n // RENDER_MAX_SSAA) + 1", "    return True",
           (T_REF, "-k", "wide_image")),
    Mutant("reference chain: the levels rendered at the ladder's ssaa, not the chain's", "qjulia/validate/reference.py",
           '    return {**ladder_level(k), "ssaa": reference_ssaa(k)}', "    return ladder_level(k)",
           (T_REF, "-k", "same_references")),
    Mutant("reference certificate: one refinement's move within the tolerance settles the figure",
           "qjulia/validate/reference.py", "FIGURE_STEPS = 2\n", "FIGURE_STEPS = 1\n", (T_REF, "-k", "single_dip")),
    Mutant("reference certificate: the figure's last move not checked", "qjulia/validate/reference.py",
           "zip(p[-FIGURE_STEPS - 1:-1], p[-FIGURE_STEPS:])", "zip(p[-FIGURE_STEPS - 2:-2], p[-FIGURE_STEPS - 1:-1])",
           (T_REF, "-k", "figure_settled")),
    Mutant("reference certificate: a NaN move settles the figure", "qjulia/validate/reference.py",
           "    return all(d <= FIGURE_TOL_DB for d in _checked_moves(p))",
           "    return not any(d > FIGURE_TOL_DB for d in _checked_moves(p))",
           (T_REF, "-k", "figure_settled")),
    Mutant("reference error bar: from the last move alone (a last move that dips shrinks it)",
           "qjulia/validate/reference.py", "    big = math.nan if any(math.isnan(x) for x in moves) else max(moves)\n",
           "    big = d\n", (T_REF, "-k", "shrink")),
    Mutant("render budget report: a re-sweep of some scenes stamps the others' views of another rule",
           "tools/speed_vs_error.py", "    why = saved_results_problem(results) if sweep and kept else None\n",
           "    why = None\n", ("tests/tools/test_speed_vs_error.py", "-k", "subset")),
    Mutant("render budget report: the README's figures from a sweep of another rule",
           "tools/readme_figures.py", "    why = saved_problem()\n", "    why = None\n",
           ("tests/tools/test_readme_figures.py", "-k", "another_rule")),
    Mutant("render budget report: a sweep certified by another figure test is reported", "tools/speed_vs_error.py",
           '    if results.get("certificate") != rule:', "    if False:",
           ("tests/tools/test_speed_vs_error.py", "-k", "refused_in_one_line")),
    Mutant("render budget report: the search by cost with references leaves out a met row's own levels",
           "tools/speed_vs_error.py", "            best = lower(r) + extra\n", '            best = r["de_evals"] + extra\n',
           ("tests/tools/test_speed_vs_error.py", "-k", "every_extension")),
    Mutant("mesher: grid points with an FMA (another rounding than numpy's)", PK,
           "    return _ray_point(lo, i, h)", "    return lo + i * h",
           ("tests/fractal/test_packets.py", "-k", "grid_points_round")),
]


# ----------------------------------------------------------------------------

def tracked_files(root: Path) -> list[str]:
    out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=root,
                         capture_output=True, text=True, check=True).stdout
    return [x for x in out.splitlines() if x and (root / x).is_file()]


def sync(src: Path, dst: Path) -> int:
    """Make dst hold src's files (contents and mtimes); returns how many were copied."""
    n = 0
    for rel in tracked_files(src):
        a, b = src / rel, dst / rel
        sa = a.stat()
        if b.exists():
            sb = b.stat()
            if sb.st_size == sa.st_size and sb.st_mtime_ns == sa.st_mtime_ns and b.read_bytes() == a.read_bytes():
                continue
        b.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(a, b)
        n += 1
    return n


def _default_sigint():
    """Tests send real SIGINTs; a tool started in the background inherits SIGINT ignored."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def run_tests(work: Path, tests, timeout: float) -> tuple[str, float, str]:
    env = {**os.environ, "PYTHONPATH": str(work), "PYOPENGL_PLATFORM": "egl"}
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests]
    t0 = time.perf_counter()
    try:
        p = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True, timeout=timeout,
                           preexec_fn=_default_sigint)
    except subprocess.TimeoutExpired:
        return "caught (timeout)", time.perf_counter() - t0, ""
    dt = time.perf_counter() - t0
    tail = (p.stdout + p.stderr).strip().splitlines()[-1:] or [""]
    if p.returncode == 0:
        return "survived", dt, tail[0]
    if p.returncode == 1:
        return "caught", dt, tail[0]
    if p.returncode == 5:
        return "error (no test selected)", dt, tail[0]
    return f"caught (pytest exit {p.returncode})", dt, tail[0]


def numba_cache_files(d: Path) -> list[Path]:
    c = d / "__pycache__"
    return sorted(p for p in c.glob("*") if p.suffix in (".nbi", ".nbc")) if c.is_dir() else []


def apply_and_run(work: Path, m: Mutant, timeout: float) -> tuple[str, float, str]:
    path = work / m.file
    if not path.exists():
        return "not applicable (file gone)", 0.0, ""
    text = path.read_text()
    k = text.count(m.original)
    if k != 1:
        return f"not applicable (snippet found {k} times)", 0.0, ""
    st = path.stat()
    fractal = path.parent.name == "fractal" and "from numba" in text   # a numba kernel file
    stash = Path(tempfile.mkdtemp(prefix="qjulia-nbcache-"))
    try:
        if fractal:  # numba does not track cross-file dependencies: compile this folder afresh
            for f in numba_cache_files(path.parent):
                shutil.move(str(f), stash / f.name)
        path.write_text(text.replace(m.original, m.replacement))
        os.utime(path, ns=(st.st_atime_ns, time.time_ns()))
        return run_tests(work, m.tests, timeout)
    finally:
        path.write_text(text)
        os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
        if fractal:
            for f in numba_cache_files(path.parent):
                f.unlink()
            for f in stash.iterdir():
                shutil.move(str(f), path.parent / "__pycache__" / f.name)
        shutil.rmtree(stash, ignore_errors=True)


def baseline(work: Path, mutants, timeout: float) -> tuple[bool, str]:
    """Run the union of the selections (by file, with the union of their -k expressions)."""
    by_file: dict[str, set] = {}
    for m in mutants:
        f, rest = m.tests[0], m.tests[1:]
        by_file.setdefault(f, set()).add(rest[1] if rest[:1] == ("-k",) else None)
    for f, ks in sorted(by_file.items()):
        args = (f,) if None in ks else (f, "-k", " or ".join(f"({k})" for k in sorted(ks)))
        res, dt, tail = run_tests(work, args, timeout * 3)
        if res != "survived":
            return False, f"baseline {' '.join(args)}: {res} ({tail})"
    return True, ""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workdir", default="/tmp/qjulia-mutants", help="the fixed copy of the repository")
    ap.add_argument("--timeout", type=float, default=300.0, help="seconds per mutant's tests")
    ap.add_argument("--only", nargs="+", help="names (or parts of names) of the mutants to run")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--no-baseline", action="store_true", help="skip the unmutated run of the selections")
    a = ap.parse_args(argv)
    mutants = [m for m in MUTANTS if not a.only or any(o in m.name for o in a.only)]
    if a.list:
        for m in mutants:
            print(f"{m.name} | {m.file} | {' '.join(m.tests)}")
        return 0
    t0 = time.perf_counter()
    work = Path(a.workdir)
    work.mkdir(parents=True, exist_ok=True)
    copied = sync(ROOT, work)
    print(f"workdir {work}: {copied} files updated", file=sys.stderr)
    if not a.no_baseline:
        ok, why = baseline(work, mutants, a.timeout)
        print(f"baseline: {'passes' if ok else why} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
        if not ok:
            return 1
    rows = []
    for i, m in enumerate(mutants, 1):
        res, dt, tail = apply_and_run(work, m, a.timeout)
        rows.append((m, res, dt))
        print(f"[{i}/{len(mutants)}] {res:12s} {dt:6.1f} s  {m.name}  ({tail})", file=sys.stderr, flush=True)
    total = time.perf_counter() - t0
    print("| # | mutant | file | tests | result | s |")
    print("|---|---|---|---|---|---|")
    for i, (m, res, dt) in enumerate(rows, 1):
        print(f"| {i} | {m.name} | `{m.file}` | `{' '.join(m.tests)}` | {res} | {dt:.1f} |")
    caught = sum(r.startswith("caught") for _, r, _ in rows)
    surv = sum(r == "survived" for _, r, _ in rows)
    na = sum(r.startswith("not applicable") for _, r, _ in rows)
    err = len(rows) - caught - surv - na
    print(f"\n{caught} caught, {surv} survived, {na} not applicable, {err} errors, of {len(rows)} mutants; "
          f"total {total / 60:.1f} min (`python tools/mutate.py`)")
    return 0 if surv == 0 and err == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
