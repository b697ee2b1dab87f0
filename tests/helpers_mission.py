"""What the mission tests share."""


def mcap_topics(path):
    """The topics of an MCAP log, and its message count."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        return {ch.topic for ch in reader.get_summary().channels.values()}, \
            sum(1 for _ in make_reader(open(path, "rb")).iter_messages())
