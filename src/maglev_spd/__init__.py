"""maglev-spd: speed and position detection for maglev trains from onboard sensor signals."""

__version__ = "0.1.0"
