import click


@click.command("convert")
def bench_convert() -> None:
    """placeholder"""
