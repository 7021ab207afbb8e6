from rap_research.cli import main

main()
