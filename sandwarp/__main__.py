from sandwarp.cli.main import main

main()
