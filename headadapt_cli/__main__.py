from headadapt_cli.cli import main

main()
