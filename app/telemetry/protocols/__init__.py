"""One module per telemetry wire format; :mod:`app.telemetry.decoders` is their public face."""

__all__: list[str] = []
