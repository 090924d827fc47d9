from exosim.cli import main

main()
