"""Model definitions built with contin's public API (installed as ``contin.models``)."""
