"""Sky and light of a simulated scene: sun, sky radiance, clouds, haze colour.

Radiometry is linear RGB, 1 = white at full exposure. The clear sky is a horizon-to-zenith gradient
plus the sun's glow, tabulated over (elevation, azimuth from the sun); clouds are fBm value noise on
a layer at 1500 m, faded towards the horizon (through the haze and below 4° elevation, so that they
never make an edge at the horizon); overcast and fog grey the sky. The air light — the colour haze
tends to — is the clear sky at the horizon in each azimuth.
"""

from __future__ import annotations

import cv2
import numpy as np

_CLOUD_H_M = 1500.0
_CLEAR_ZEN = np.array([0.09, 0.17, 0.38], np.float32)
_CLEAR_HOR = np.array([0.60, 0.66, 0.74], np.float32)
_GREY = np.array([0.50, 0.52, 0.55], np.float32)
_FOG = np.array([0.62, 0.63, 0.64], np.float32)
_SUN = np.array([1.0, 0.95, 0.85], np.float32)
_LUT_E, _LUT_A, _LUT_AIR = 512, 1024, 4097


class ValueNoise:
    """Smooth 2-D value noise on a periodic lattice (for clouds)."""

    def __init__(self, rng: np.random.Generator, n: int = 256):
        self.n = n
        self.g = rng.uniform(0.0, 1.0, size=(n, n)).astype(np.float32)

    def __call__(self, x, y):
        xi, yi = np.floor(x), np.floor(y)
        fx, fy = (x - xi).astype(np.float32), (y - yi).astype(np.float32)
        fx, fy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
        i0, j0 = xi.astype(np.int64) % self.n, yi.astype(np.int64) % self.n
        i1, j1 = (i0 + 1) % self.n, (j0 + 1) % self.n
        g = self.g
        a = g[j0, i0] * (1 - fx) + g[j0, i1] * fx
        b = g[j1, i0] * (1 - fx) + g[j1, i1] * fx
        return a * (1 - fy) + b * fy

    def fbm(self, x, y, octaves=4):
        s, amp, tot = 0.0, 1.0, 0.0
        for o in range(octaves):
            s = s + amp * self(x * 2.0 ** o + 17.0 * o, y * 2.0 ** o - 9.0 * o)
            tot += amp
            amp *= 0.5
        return s / tot


_CLOUD_CELL_M = 2500.0  # cloud noise lattice cell on the cloud layer
_TILE_PX_PER_CELL = 16
_TILE_CELLS = 64


def _cloud_tile(rng: np.random.Generator) -> np.ndarray:
    """Periodic fBm tile (3 octaves of value noise), _TILE_CELLS lattice cells wide."""
    noise = ValueNoise(rng, n=_TILE_CELLS)
    g = np.arange(_TILE_CELLS * _TILE_PX_PER_CELL, dtype=np.float64) / _TILE_PX_PER_CELL
    x, y = np.meshgrid(g, g)
    return np.ascontiguousarray(noise.fbm(x, y, octaves=3).astype(np.float32))


def _remap_1d(table: np.ndarray, x, y, border) -> np.ndarray:
    """Bilinear lookup of a 2-D (optionally multi-channel) table at n points (x = column, y = row)."""
    n = len(x)
    cols = 1024
    rows = max(1, -(-n // cols))
    mx = np.zeros(rows * cols, np.float32)
    my = np.zeros(rows * cols, np.float32)
    mx[:n] = x
    my[:n] = y
    out = cv2.remap(table, mx.reshape(rows, cols), my.reshape(rows, cols), cv2.INTER_LINEAR, borderMode=border)
    return out.reshape((rows * cols,) + table.shape[2:])[:n]


def _sample_tile(tile: np.ndarray, x, y) -> np.ndarray:
    """Bilinear, wrapping lookup of a square periodic ``tile`` at pixel coordinates (x, y)."""
    size = tile.shape[0]
    return _remap_1d(tile, np.mod(x, size), np.mod(y, size), cv2.BORDER_WRAP)


def _sample_lut(lut: np.ndarray, x, y) -> np.ndarray:
    """Bilinear lookup of an (rows, cols, 3) table, clamped at its borders."""
    return _remap_1d(lut, x, y, cv2.BORDER_REPLICATE)


class Sky:
    """Sun, sky and haze colour of one dataset (weather fixed over its few minutes)."""

    def __init__(self, weather, rng: np.random.Generator):
        self.wx = weather
        self._cloud_tile = _cloud_tile(rng)
        self._set_light(float(np.clip(1.0 - weather.visibility_m / 15000.0, 0.0, 1.0)))

    def _set_light(self, fog: float):
        """Sky colours and illuminance (sun, sky ambient) from overcast and fog (0 … 1)."""
        wx = self.wx
        oc = wx.overcast
        self.fog = fog
        zen = (1 - oc) * _CLEAR_ZEN + oc * _GREY
        hor = (1 - oc) * _CLEAR_HOR + oc * _GREY * 1.1
        self.zen = (1 - fog) * zen + fog * _FOG
        self.hor = (1 - fog) * hor + fog * _FOG
        es = np.radians(wx.sun_elevation_deg)
        self.sun_el = es
        k_sun = (1.0 - 0.85 * oc) * (1.0 - 0.95 * fog)
        self.e_sun = _SUN * np.float32(k_sun)
        self.e_amb = np.float32(0.35 + 0.25 * oc) * (0.6 * self.hor + 0.4 * self.zen) / 0.6

    def sun_dir_level(self, heading_deg: float) -> np.ndarray:
        """Unit vector to the sun in the level frame of a ship heading ``heading_deg``."""
        a = np.radians(self.wx.sun_azimuth_deg - heading_deg)
        e = self.sun_el
        return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), -np.sin(e)])

    def _sky_model(self, e, d_az):
        """Clear-sky radiance (n, 3) at elevation e ≥ 0 and azimuth d_az from the sun (rad)."""
        e = np.asarray(e, np.float32)
        t = (1.0 - np.exp(-e / np.float32(0.18)))[:, None]
        L = self.hor[None, :] + (self.zen - self.hor)[None, :] * t
        cosang = np.sin(e) * np.float32(np.sin(self.sun_el)) + np.cos(e) * np.float32(np.cos(self.sun_el)) * np.cos(
            np.asarray(d_az, np.float32))
        xa = np.float32(1.0) - cosang  # ≈ angle² / 2
        glow = (np.exp(-xa / np.float32(0.0025)) * 0.35 + np.exp(-xa / np.float32(0.09)) * 0.10)[:, None]
        return (L + glow * self.e_sun[None, :]).astype(np.float32)

    def radiance(self, elev, az_true_rad, E0, N0, with_clouds=True):
        """Sky radiance (n, 3) for elevations (rad; below 0 taken as 0) and true azimuths (rad).

        The clear sky comes from a table over (elevation, azimuth from the sun) sampled every 0.003
        rad (its narrowest feature, the sun's glow, is 0.07 rad wide); clouds and the sun's disc are
        added per pixel.
        """
        if not hasattr(self, "_sky_lut"):
            ee, dd = np.meshgrid(np.linspace(0.0, np.pi / 2, _LUT_E), np.linspace(0.0, np.pi, _LUT_A), indexing="ij")
            self._sky_lut = self._sky_model(ee.ravel(), dd.ravel()).reshape(_LUT_E, _LUT_A, 3)
        e = np.clip(np.asarray(elev, np.float32), 0.0, np.float32(np.pi / 2))
        sa = np.float32(np.radians(self.wx.sun_azimuth_deg))
        d_az = np.abs(np.mod(np.asarray(az_true_rad, np.float32) - sa + np.float32(np.pi), np.float32(2 * np.pi)) - np.float32(np.pi))
        L = _sample_lut(self._sky_lut, d_az * np.float32((_LUT_A - 1) / np.pi), e * np.float32((_LUT_E - 1) / (np.pi / 2)))
        if with_clouds and self.wx.cloud_cover > 0.0 and self.fog < 0.95:
            tan_e = np.tan(np.maximum(e, 0.01))
            d = _CLOUD_H_M / tan_e
            x = (E0 + d * np.sin(az_true_rad)) * (_TILE_PX_PER_CELL / _CLOUD_CELL_M)
            y = (N0 + d * np.cos(az_true_rad)) * (_TILE_PX_PER_CELL / _CLOUD_CELL_M)
            n = _sample_tile(self._cloud_tile, x, y)
            c0 = 0.75 - 0.55 * self.wx.cloud_cover
            dens = np.clip((n - c0) / 0.2, 0.0, 1.0)
            dens = dens * dens * (3 - 2 * dens)
            fade = np.clip((e - 0.012) / (0.07 - 0.012), 0.0, 1.0) * np.exp(-d / (0.5 * self.wx.visibility_m))
            shade = (0.55 + 0.45 * np.clip((n - c0) * 2.0, 0.0, 1.0))[:, None]
            cloud = (0.85 * self.hor + 0.15)[None, :] * shade * (1.0 - 0.6 * self.fog)
            a = (dens * fade * (1.0 - self.fog))[:, None].astype(np.float32)
            L = L * (1 - a) + cloud.astype(np.float32) * a
        if with_clouds and self.fog < 0.9:
            near_sun = (np.abs(e - np.float32(self.sun_el)) < 0.006) & (d_az < 0.05)
            if np.any(near_sun):
                ce = np.cos(e[near_sun])
                cosang = np.sin(e[near_sun]) * np.sin(self.sun_el) + ce * np.cos(self.sun_el) * np.cos(d_az[near_sun])
                disc = np.flatnonzero(near_sun)[cosang > 1.0 - 1.1e-5]  # the sun's disc (0.27° radius)
                L[disc] = 20.0 * self.e_sun
        return L

    def air_light(self, az_true_rad):
        """Radiance of the air towards a true azimuth at the horizon (the haze colour), (n, 3)."""
        if not hasattr(self, "_air_lut"):
            a = np.linspace(-np.pi, np.pi, _LUT_AIR)
            self._air_lut = self._sky_model(np.zeros_like(a), a - np.radians(self.wx.sun_azimuth_deg))[None]
        az = np.atleast_1d(np.asarray(az_true_rad, np.float32))
        x = np.mod(az + np.float32(np.pi), np.float32(2 * np.pi)) * np.float32((_LUT_AIR - 1) / (2 * np.pi))
        return _sample_lut(self._air_lut, x, np.zeros_like(x))
