from lcprep.cli import main

main()
