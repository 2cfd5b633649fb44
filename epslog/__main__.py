from epslog.cli import main

main()
