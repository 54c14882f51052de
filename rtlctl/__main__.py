from rtlctl.cli import main

main()
