"""`navren drone`'s flags (drone_client/__main__.py) state no default of their own."""


def test_the_drone_clients_flags_take_their_defaults_from_its_settings():
    """The drone's timers are stated once (drone_client/safety.py, primitives.py), not again in argparse."""
    from drone_client.__main__ import build_parser
    from drone_client.primitives import PrimitiveSettings
    from drone_client.safety import SafetySettings

    args = build_parser().parse_args([])
    s, p = SafetySettings(), PrimitiveSettings()
    assert (args.hover_after_s, args.land_after_s, args.settle_s) == (s.hover_after_s, s.land_after_s, p.settle_s)
