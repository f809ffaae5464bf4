import click

@click.group()
def cli() -> None:
    """stickslip."""
