"""The sea surface: band-limited waves, Fresnel reflection, sun glitter, haze.

Waves are a sum of sinusoids (wind sea and swell, deep-water dispersion). Each component is
attenuated by the pixel's ground footprint along its direction (box filter of the pixel plus the
optics' blur), and the slope variance it loses below the pixel is handed to the glitter
distribution: waves fade and glitter spreads with distance instead of aliasing. A wave facet's
tilt sets the grazing angle, the Fresnel reflectance (Schlick, n = 1.33) and the sky it mirrors;
the water body adds a dark blue-green; Cox–Munk-like glitter mirrors the sun; Koschmieder haze
mixes in the air light with range.
"""

from __future__ import annotations

import numpy as np

from seaeye_calib.sim import npgeom

G = 9.81
_WATER = np.array([0.012, 0.030, 0.040], np.float32)
_N_BAND = 12  # samples across a horizon pixel


class Sea:
    """Wave field and sea shading of one dataset."""

    def __init__(self, weather, rng: np.random.Generator, sky, *, height_m: float, r_eff_m: float,
                 blur_sigma_px: float):
        self.wx = weather
        self.sk = sky
        self.height = height_m
        self.r_eff = r_eff_m
        self.dip = npgeom.dip_rad(height_m, r_eff_m)
        self.s_h = npgeom.horizon_distance_m(height_m, r_eff_m)
        self.blur = blur_sigma_px
        self._waves(rng)

    def _waves(self, rng):
        """Wind sea and swell as a sum of sinusoids (deep-water dispersion ω² = g k).

        Wavelengths are drawn log-uniformly from 0.4 m to the wind sea's peak (plus a longer swell
        from another direction); directions spread ±~40° about the wind. Slope variance is shared
        equally per component (the saturation range of a k⁻³ height spectrum) and adds up to 70 %
        of the Cox–Munk mean-square slope 0.003 + 0.00512·U; the rest is capillaries, always below
        a pixel, which widen the glitter.
        """
        U = self.wx.wind_mps
        self.slope_var = 0.003 + 0.00512 * U  # Cox–Munk total mean-square slope
        lam_p = float(np.clip(2 * np.pi * U * U / (G * 0.877 ** 2), 6.0, 120.0))
        K_wind, K_swell = 16, 2
        lam = np.exp(rng.uniform(np.log(0.4), np.log(lam_p), size=K_wind))
        dirs = np.radians(self.wx.wind_from_deg + 180.0) + rng.normal(0.0, 0.7, size=K_wind)
        swell_dir = np.radians(self.wx.wind_from_deg + 180.0 + rng.uniform(-70.0, 70.0))
        lam = np.concatenate([lam, rng.uniform(1.2, 2.5, size=K_swell) * lam_p])
        dirs = np.concatenate([dirs, swell_dir + rng.normal(0.0, 0.15, size=K_swell)])
        order = np.argsort(lam)
        lam, dirs = lam[order], dirs[order]
        self.k = 2 * np.pi / lam
        self.dx, self.dy = np.sin(dirs), np.cos(dirs)  # (east, north) of propagation
        resolved = 0.7 * self.slope_var
        w = np.where(lam > lam_p, 0.25, 1.0) * rng.uniform(0.6, 1.4, size=len(lam))
        self.a = np.sqrt(2.0 * resolved * w / w.sum())  # slope amplitude per component
        self.omega = np.sqrt(G * self.k)
        self.phi = rng.uniform(0.0, 2 * np.pi, size=len(lam))
        self.var_cap = self.slope_var - resolved  # always unresolved (capillaries)

    def radiance(self, fr, dep, az_true, sea_m):
        """Sea radiance (n, 3) for the pixels of ``sea_m``."""
        vis = fr.visibility_m
        below = sea_m & (dep > self.dip)
        s = np.full(dep.shape, self.s_h)
        s[below] = np.minimum(npgeom.range_of_depression(dep[below], self.height, self.r_eff), self.s_h)
        sin_t, cos_t = np.sin(az_true), np.cos(az_true)
        E = (s * sin_t).astype(np.float32)  # sea point east / north of the camera
        N = (s * cos_t).astype(np.float32)
        dEv, dEu = np.gradient(E)
        dNv, dNu = np.gradient(N)
        m = sea_m
        fvar = np.float32(1.0 / 12.0 + self.blur ** 2)
        A = ((dEu * dEu + dEv * dEv) * fvar)[m]
        B = ((dEu * dNu + dEv * dNv) * fvar)[m]
        C = ((dNu * dNu + dNv * dNv) * fvar)[m]
        fp = A + C  # footprint² (m²): no component with 0.5 k² fp > 7 survives (attenuation < 1e-3)
        fp[~(dep[m] > self.dip)] = np.inf
        # components sorted by wavelength: component j survives where fp < thr[j] (thresholds rise with
        # j), i.e. where the number of surviving components is ≥ K − j. Ordering pixels by that number
        # (a radix sort of small integers) makes every component's pixels a prefix.
        K = len(self.k)
        thr = (14.0 / self.k ** 2).astype(np.float32)
        level = (K - np.searchsorted(thr, fp, side="right")).astype(np.uint8)
        order = np.argsort(-level.astype(np.int16), kind="stable")
        counts = np.bincount(level, minlength=K + 1)  # pixels with exactly L survivors
        at_least = np.cumsum(counts[::-1])[::-1]  # at_least[L] = pixels with ≥ L survivors
        A, B, C = A[order], B[order], C[order]
        Eo, No = E[m][order], N[m][order]
        n = len(Eo)
        sE = np.zeros(n, np.float32)
        sN = np.zeros(n, np.float32)
        lost = np.full(n, np.float32(0.5 * np.sum(self.a ** 2)))
        for i in range(K):
            dx, dy, k = np.float32(self.dx[i]), np.float32(self.dy[i]), np.float32(self.k[i])
            nl = int(at_least[K - i])
            if nl == 0:
                continue
            # phase of the component at the camera (float64: the ship has moved kilometres)
            ph0 = (self.k[i] * (self.dx[i] * fr.E_m + self.dy[i] * fr.N_m) - self.omega[i] * fr.t + self.phi[i]) % (2 * np.pi)
            att = np.exp(np.float32(-0.5) * k * k * (dx * dx * A[:nl] + np.float32(2.0) * dx * dy * B[:nl] + dy * dy * C[:nl]))
            lost[:nl] -= np.float32(0.5 * self.a[i] ** 2) * att * att
            c = np.float32(self.a[i]) * att * np.cos(k * (dx * Eo[:nl] + dy * No[:nl]) + np.float32(ph0))
            sE[:nl] += dx * c
            sN[:nl] += dy * c
        inv = np.empty_like(order)
        inv[order] = np.arange(n)
        sE, sN, lost = sE[inv], sN[inv], lost[inv]
        dep_m, azt = dep[m].astype(np.float32), az_true[m].astype(np.float32)
        sin_a, cos_a = sin_t[m].astype(np.float32), cos_t[m].astype(np.float32)
        s_m = s[m].astype(np.float32)
        s_al = sE * sin_a + sN * cos_a  # surface rising away from the camera: facet faces the camera
        s_cr = sE * cos_a - sN * sin_a
        return self._shade(dep_m, azt, s_m, s_al, s_cr, lost, fr)

    def _shade(self, dep_m, azt, s_m, s_al, s_cr, lost, fr):
        """Sea radiance (n, 3) from the view depression, azimuth, range, resolved facet slopes (along
        and across the view) and the slope variance lost below the pixel (all float32)."""
        f32 = np.float32
        var_ax = f32(0.5) * (f32(self.var_cap) + lost)
        g = np.maximum(dep_m + s_al, f32(0.0))
        g_eff = np.sqrt(g * g + var_ax)
        F = f32(0.02) + f32(0.98) * (f32(1.0) - np.sin(np.minimum(g_eff, f32(np.pi / 2)))) ** 5
        e_r = f32(2.0) * g_eff - dep_m
        az_r = azt + f32(2.0) * s_cr
        L_refl = self.sk.radiance(e_r, az_r, fr.E_m, fr.N_m, with_clouds=False)
        L_water = _WATER * (self.sk.e_amb.mean() + 0.3 * self.sk.e_sun.mean() * np.sin(self.sk.sun_el))
        T = np.exp(f32(-3.912 / fr.visibility_m) * s_m)
        a1 = T * F
        L = L_refl
        L *= a1[:, None]
        L += (T - a1)[:, None] * L_water[None, :]
        air = self.sk.air_light(azt)
        air *= (1 - T)[:, None]
        L += air
        # glitter: facet slope needed to mirror the sun, against the unresolved slope distribution
        # (evaluated where it is above 1e-4 of its peak)
        da = f32(0.5) * (f32(self.sk.sun_el) - e_r)
        live = np.flatnonzero(da * da < f32(18.0) * var_ax)
        if len(live):
            sa = f32(np.radians(self.wx.sun_azimuth_deg))
            va, daa = var_ax[live], da[live]
            dc = f32(0.5 * np.cos(self.sk.sun_el)) * (np.mod(sa - az_r[live] + f32(np.pi), f32(2 * np.pi)) - f32(np.pi))
            pdf = np.exp(-(daa * daa + dc * dc) / (f32(2.0) * va)) / (f32(2.0 * np.pi) * va)
            dl = dep_m[live]
            F_sun = f32(0.02) + f32(0.98) * (f32(1.0) - np.sin(f32(0.5) * (f32(self.sk.sun_el) + dl))) ** 5
            # Cox–Munk L = E F p / (4 cos θv cos⁴β); shadowing and masking keep it finite at grazing views
            glit = f32(0.15 / 4.0) * F_sun * pdf / np.maximum(np.sin(dl), f32(0.3)) * T[live]
            L[live] += glit[:, None] * self.sk.e_sun[None, :]
        return L

    def band_radiance(self, fr, dep, gn, az_true, band):
        """Pixel-area mean of the sea radiance for pixels near the horizon (``band``), (n, 3).

        Within a pixel next to the horizon the sea's range runs from the horizon distance to a few
        kilometres, and its haze with it; the sea part of the pixel is sampled at _N_BAND points
        along the horizon's normal (every wave is far below the pixel there: fully filtered sea).
        """
        f32 = np.float32
        d0, g0, az = dep[band], gn[band], az_true[band].astype(np.float32)
        n = len(d0)
        acc = np.zeros((n, 3), np.float32)
        cnt = np.zeros(n, np.float32)
        lost = np.full(n, f32(0.5 * np.sum(self.a ** 2)))
        zero = np.zeros(n, np.float32)
        for j in range(_N_BAND):
            dj = d0 + ((j + 0.5) / _N_BAND - 0.5) * g0
            sea = dj > self.dip
            if not np.any(sea):
                continue
            sj = npgeom.range_of_depression(np.where(sea, dj, 0.0), self.height, self.r_eff)
            sj = np.where(sea, np.minimum(sj, self.s_h), self.s_h).astype(np.float32)
            L = self._shade(dj.astype(np.float32), az, sj, zero, zero, lost, fr)
            acc += L * sea[:, None]
            cnt += sea
        lim = self._shade(np.full(n, f32(self.dip)), az, np.full(n, f32(self.s_h)), zero, zero, lost, fr)
        return np.where(cnt[:, None] > 0, acc / np.maximum(cnt, 1)[:, None], lim)
