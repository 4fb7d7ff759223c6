"""A small deterministic Gaussian generator that the C plant reproduces bit for bit.

xorshift64* gives 64-bit integers; the top 53 bits make a uniform double in (0, 1);
Box-Muller turns pairs into standard normal samples (both are used, cosine first).
"""

from __future__ import annotations

MASK64 = (1 << 64) - 1
MULTIPLIER = 0x2545F4914F6CDD1D


def seed_state(seed: int) -> int:
    """A non-zero 64-bit state from any integer seed (splitmix64 finaliser)."""
    z = (seed + 0x9E3779B97F4A7C15) & MASK64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
    z ^= z >> 31
    return z or 1


class GaussianNoise:
    def __init__(self, seed: int):
        self.state = seed_state(seed)
        self.spare: float | None = None

    def _next_u64(self) -> int:
        x = self.state
        x ^= x >> 12
        x ^= (x << 25) & MASK64
        x ^= x >> 27
        self.state = x
        return (x * MULTIPLIER) & MASK64

    def uniform(self) -> float:
        """Uniform in (0, 1): (top 53 bits + 0.5) / 2^53."""
        return ((self._next_u64() >> 11) + 0.5) * (1.0 / 9007199254740992.0)

    def normal(self) -> float:
        if self.spare is not None:
            out, self.spare = self.spare, None
            return out
        u1, u2 = self.uniform(), self.uniform()
        first, self.spare = _normal_pair(u1, u2)
        return first


def _make_normal_pair():
    from tpmgen.model import numeric
    from tpmgen.symbolic import sensors

    # Scalar libm calls (math's), as the C firmware makes them.
    return numeric.lambdify((sensors.uniform_1, sensors.uniform_2), sensors.box_muller(), scalar=True)


_normal_pair = _make_normal_pair()
